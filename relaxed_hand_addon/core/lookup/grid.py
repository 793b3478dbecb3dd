"""The orientation grid: rows of inclination -90..90 degrees, columns of rotation -180..180."""

import math

import numpy as np

from ..errors import RelaxedHandError


def grid_axes(step_deg):
    """(inclinations, rotations) in radians of a grid with this spacing."""
    step = float(step_deg)
    if not (math.isfinite(step) and 0.25 <= step <= 30 and abs(180.0 / step - round(180.0 / step)) < 1e-9):
        raise RelaxedHandError(f"The grid spacing must divide 180 degrees and lie in 0.25..30, not {step_deg!r}.")
    n_inc = int(round(180.0 / step)) + 1
    n_rot = int(round(360.0 / step))
    inc = np.radians(np.linspace(-90.0, 90.0, n_inc))
    rot = np.radians(-180.0 + step * np.arange(n_rot))
    return inc, rot
