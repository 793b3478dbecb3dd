"""Exceptions of the core.  Each carries one sentence meant for the user."""


class RelaxedHandError(Exception):
    """Base class: the message is a complete sentence naming the problem."""


class GeometryError(RelaxedHandError):
    """The hand geometry is unusable (degenerate, non-finite, impossible)."""


class TuningError(RelaxedHandError):
    """The tuning inputs cannot be met (e.g. a deviation gravity cannot produce)."""


class SimulationError(RelaxedHandError):
    """The physics diverged or MuJoCo raised a warning; no result is returned."""


class ModelFileError(RelaxedHandError):
    """A stored model file is missing, truncated, corrupted or of another version."""


class TrajectoryError(RelaxedHandError):
    """A forearm trajectory is malformed (shapes, non-finite values, time order)."""


class NoHandError(RelaxedHandError):
    """An armature has no hand of the side asked for (nothing to detect, or another side only)."""
