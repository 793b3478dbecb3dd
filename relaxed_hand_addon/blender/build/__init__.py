"""Building: detecting a rig's hands, measuring, tuning and sampling them, storing the model."""
