"""What the features share: rigs and scenes read, poses written, models stored in the .blend,
the built hands of a session, operator helpers and the handlers' pause."""
