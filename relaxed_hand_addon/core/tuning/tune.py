"""Tuning a hand end to end: its passive joints (either law), then its damping; the stiffness
scales the panel offers."""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Optional

import numpy as np

from ..blas_threads import one_blas_thread
from ..errors import TuningError
from ..hand import mjcf
from ..hand.dofs import DAMPING_GROUPS, DOF_NAMES, N_DOF, dof_group
from ..hand.dofs import default_deviations, default_rest_angles, joint_ranges
from ..hand.geometry import HandGeometry, validate
from .calibration import calibration_members, calibration_residuals, checked_inputs
from .damping import SETTLE_BAND, fit_damping_factors, paper_data_times
from .paper import paper_stiffness
from .physiological import physiological_law
from .tuned_hand import DEFAULT_LIMIT_STIFFNESS_RATIO, PASSIVE_MODELS, TunedHand


@one_blas_thread
def tune(
    hand: HandGeometry,
    set_points=None,
    deviations=None,
    *,
    limit_mode: str = "mujoco",
    relaxation_times: Optional[dict] = None,
    fit_damping: Optional[bool] = True,
    limit_stiffness_ratio: float = DEFAULT_LIMIT_STIFFNESS_RATIO,
    passive: str = "physiological",
    tenodesis: bool = True,
):
    """Tune a hand: returns a :class:`TunedHand`.

    hand: a HandGeometry.  passive: "physiological" (the default: soft about a
    rest angle, stiffening toward the range ends, measured stiffness; see
    :mod:`.physiological`) or "paper" ([NS06]'s linear springs, exactly as the
    paper tunes them).  tenodesis: the physiological model's finger rest angles
    follow the wrist's flexion ([Su05]); ignored by the paper's model.
    set_points / deviations: radians, 23-sequences or {dof: value} dicts
    overriding [NS06] Table 2 (a deviation of None = untuned); in both models the
    hand rests at set point + deviation in the DOF's calibration orientation.
    relaxation_times: {"wrist_flexion", "wrist_deviation", "fingers"} seconds,
    default Table 1.  fit_damping: True fits the damping to them; False takes a
    factor of 0.2 s; None returns (the undamped hand, what :func:`with_damping`
    needs) for a caller that fits it itself.  Raises TuningError naming the DOF
    when a deviation cannot be produced by gravity.
    """
    t_start = time.perf_counter()
    validate(hand)
    if passive not in PASSIVE_MODELS:
        raise TuningError(f"The passive model must be 'physiological' or 'paper', not {passive!r}.")
    if limit_mode not in mjcf.LIMIT_MODES:
        raise TuningError(f"The limit mode must be one of {', '.join(mjcf.LIMIT_MODES)}, not {limit_mode!r}.")
    if not (math.isfinite(limit_stiffness_ratio) and limit_stiffness_ratio >= 1):
        raise TuningError("The limit stiffness ratio must be a finite number of at least 1.")
    ranges = np.array(joint_ranges())
    qd, dev = checked_inputs(set_points, deviations, ranges, (default_rest_angles(), default_deviations()))
    tuned = np.array([d is not None for d in dev])
    observed = np.array([qd[i] + (dev[i] or 0.0) for i in range(N_DOF)])
    base = TunedHand(
        geometry=hand,
        set_points=tuple(qd),
        stiffness=tuple(np.ones(N_DOF)),
        damping=tuple(np.zeros(N_DOF)),
        damping_factors={},
        ranges=tuple(map(tuple, ranges)),
        limit_mode=limit_mode,
        limit_stiffness_ratio=limit_stiffness_ratio,
        deviations=tuple(dev),
    )
    tree = base.tree
    members = calibration_members(dev)
    if passive == "paper":
        ks, iterations = paper_stiffness(tree, qd, observed, tuned, members, ranges, limit_mode,
                                         limit_stiffness_ratio, hand.side)
        hand_k = replace(base, stiffness=tuple(ks))
        law = _paper_law_report(qd, ks, dev)
    else:
        rest, ks, ratios, coupling, slopes, sources, iterations = physiological_law(
            tree, qd, dev, observed, members, ranges, tenodesis, hand.side, limit_mode, limit_stiffness_ratio)
        hand_k = replace(base, set_points=tuple(rest), stiffness=tuple(ks), passive="physiological",
                         tenodesis=bool(tenodesis), end_ratios=tuple(map(tuple, ratios)), coupling=tuple(coupling))
        law = _physiological_law_report(hand_k, qd, slopes, sources)
    residuals = calibration_residuals(hand_k, observed, members)
    times = dict(paper_data_times(relaxation_times))
    pending = {"passive": passive, "tenodesis": bool(tenodesis) if passive == "physiological" else False,
               "iterations": iterations, "residuals": residuals, "times": times, "law": law,
               "limit_mode": limit_mode, "started": t_start}
    object.__setattr__(hand_k, "_tree", tree)
    if fit_damping is None:  # the caller fits the damping itself (see core.build)
        return hand_k, pending
    if fit_damping:
        factors, measured = fit_damping_factors(hand_k, times)
    else:
        factors = {g: 0.2 for g in DAMPING_GROUPS}
        measured = {}
    return with_damping(hand_k, pending, factors, measured)


def with_damping(hand_k, pending, factors, measured):
    """The tuned hand with its damping factors and its report (``tune``'s last step)."""
    ks = np.asarray(hand_k.stiffness)
    residuals = pending["residuals"]
    report = {
        "hand_mass_kg": mjcf.hand_mass(mjcf.compile_model(hand_k.mjcf("fixed"))),
        "passive_model": pending["passive"],
        "tenodesis": pending["tenodesis"],
        "stiffness_iterations": pending["iterations"],
        "calibration_residual_deg": {k: v for k, v in residuals.items()},
        "max_calibration_residual_deg": max((abs(v) for v in residuals.values()), default=0.0),
        "damping_factors_s": factors,
        "relaxation_time_target_s": pending["times"],
        "relaxation_time_simulated_s": measured,
        "settle_band": SETTLE_BAND,
        "limit_mode": pending["limit_mode"],
        "stiffness_N_m_per_rad": {n: float(ks[i]) for i, n in enumerate(DOF_NAMES)},
        "passive_law": pending["law"],
        "tuning_seconds": time.perf_counter() - pending["started"],
    }
    return hand_k.with_damping_factors(factors, report)


def _paper_law_report(qd, ks, dev):
    law = {}
    for i, n in enumerate(DOF_NAMES):
        law[n] = {
            "law": "linear spring about the set point ([NS06] eq. 1)",
            "stiffness_N_m_per_rad": float(ks[i]),
            "set_point_deg": math.degrees(qd[i]),
            "stiffness_source": ("[NS06] eq. 4 from the Table 2 deviation" if dev[i] is not None
                                 else "untuned rule: at most 2 degrees of gravity deflection"),
        }
    return law


_REALISED = {
    "cubic": "(in MuJoCo: a linear spring about the rest angle and one cubic tendon spring per side, "
             "fitted to the curve; see core/physics/passive.py)",
    "staircase": "(in MuJoCo: piecewise-linear springs, the curve's stiffness at three knots per side)",
}


def _physiological_law_report(hand, qd, slopes, sources):
    law = {}
    for i, n in enumerate(DOF_NAMES):
        r_lo, r_hi = hand.end_ratios[i]
        law[n] = {
            "law": "double exponential about the rest angle, stiffening toward both range ends "
                   + _REALISED[hand.spring_law],
            "stiffness_N_m_per_rad": float(hand.stiffness[i]),
            "rest_deg": math.degrees(hand.set_points[i]),
            "set_point_deg": math.degrees(qd[i]),
            "end_ratio_low": float(r_lo),
            "end_ratio_high": float(r_hi),
            "end_ratio_source": ("wrist: chosen for one rest pose (see core/tuning/physiological.py)"
                                 if n.startswith("wrist") else "[Knu00] MCP curve at its measured range ends"),
            "tenodesis_slope": float(slopes[i]),
            "tenodesis_coupling": float(hand.coupling[i]),
            "tenodesis_source": ("[Su05] slope, the tendon coupling fitted to reproduce it with the wrist held "
                                 "about its palm-down sag") if hand.coupling[i] else "",
            **sources[n],
        }
    return law


def scaled_stiffness(hand: TunedHand, wrist: float = 1.0, thumb: float = 1.0, fingers: float = 1.0) -> TunedHand:
    """The hand with stiffness (and damping, keeping the timing factor) scaled per group."""
    scale = {"wrist": wrist, "thumb": thumb, "fingers": fingers}
    for k, v in scale.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.05 <= v <= 100.0):
            raise TuningError(f"The {k} stiffness scale must be between 0.05 and 100, not {v!r}.")
    f = np.array([scale[dof_group(n)] for n in DOF_NAMES])
    return replace(
        hand,
        stiffness=tuple(np.asarray(hand.stiffness) * f),
        damping=tuple(np.asarray(hand.damping) * f),
        report=dict(hand.report, stiffness_scale=scale),
    )


__all__ = ["scaled_stiffness", "tune", "with_damping"]
