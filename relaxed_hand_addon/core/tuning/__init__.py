"""Tuning a hand ([NS06] 3.1 and beyond): its passive joints, then its damping.

- :mod:`.tuned_hand`: the result, :class:`TunedHand`;
- :mod:`.calibration`: what both passive models share (inputs, calibration
  orientations, gravity's reach);
- :mod:`.paper`: the paper's linear springs, stiffness from statics (eq. 4);
- :mod:`.physiological`: the physiological law's constants, measured
  stiffness and Table 2's calibration kept;
- :mod:`.damping`: damping factors fitted to Table 1's relaxation times;
- :mod:`.tune`: :func:`tune`, the whole tuning of a hand, and the stiffness scales.
"""

from ..hand import paper_data
from .calibration import calibration_gravity
from .damping import fit_damping_factors, relaxation_time, release_test
from .tune import scaled_stiffness, tune, with_damping
from .tuned_hand import PASSIVE_MODELS, TunedHand

__all__ = ["PASSIVE_MODELS", "TunedHand", "calibration_gravity", "fit_damping_factors", "relaxation_time",
           "release_test", "scaled_stiffness", "tune", "with_damping", "paper_data"]
