"""Sampling and lookup: the orientation grid (grid), the samplers that fill it (sampling)
and the kinematic model that stores and interpolates it (kinematic_model)."""
