"""What both passive models' tunings share: inputs, calibration orientations, gravity's reach.

Each tuned DOF has a calibration orientation ([NS06] 3.1) in which the hand,
once tuned, must rest at the observed angle (set point + Table 2 deviation).
A deviation that gravity cannot produce there (its torque points the other
way, or is almost nil) is the user's to fix, reported naming the DOF.
"""

import math

import numpy as np

from ..errors import TuningError
from ..forearm import gravity_vector
from ..hand import paper_data
from ..hand.dofs import DOF_INDEX, DOF_NAMES, FINGERS, N_DOF, calibration_of
from ..physics.statics import equilibrium

UNTUNED_MAX_DEFLECTION = math.radians(2.0)
MIN_DEVIATION = math.radians(0.1)
# Gravity torque below this fraction of the largest it could be at that joint
# counts as "gravity cannot produce this deviation".
MIN_TORQUE_FRACTION = 0.02


def _as_vector(values, default, what):
    """A 23-vector from None (defaults), a sequence, or a {dof name: value} dict."""
    out = list(default)
    if values is None:
        return out
    if isinstance(values, dict):
        for k, v in values.items():
            if k not in DOF_INDEX:
                raise TuningError(f"Unknown DOF {k!r} in the {what}.")
            out[DOF_INDEX[k]] = v
        return out
    values = list(values)
    if len(values) != N_DOF:
        raise TuningError(f"The {what} need {N_DOF} values, got {len(values)}.")
    return values


def checked_inputs(set_points, deviations, ranges, defaults):
    """(set points (23,), deviations (23 floats or None)) from the caller's values, checked:
    finite, inside the ranges, deviations only on tuned DOFs, observed angles reachable."""
    qd = np.array(_as_vector(set_points, defaults[0], "set points"), dtype=float)
    dev = _as_vector(deviations, defaults[1], "deviations")
    for i, name in enumerate(DOF_NAMES):
        if not math.isfinite(qd[i]):
            raise TuningError(f"The set point of {name} is not a finite number.")
        lo, hi = ranges[i]
        if not lo <= qd[i] <= hi:
            raise TuningError(
                f"The set point of {name} ({math.degrees(qd[i]):.1f} deg) is outside its range of motion "
                f"({math.degrees(lo):.0f} to {math.degrees(hi):.0f} deg)."
            )
        if dev[i] is not None:
            if calibration_of(name) is None:
                raise TuningError(f"{name} is not tuned by the method, so it cannot take a deviation.")
            if not math.isfinite(dev[i]):
                raise TuningError(f"The deviation of {name} is not a finite number.")
            if abs(dev[i]) < MIN_DEVIATION:
                raise TuningError(
                    f"The deviation of {name} ({math.degrees(dev[i]):.2f} deg) is too small to tune: "
                    "its stiffness would be effectively infinite."
                )
            obs = qd[i] + dev[i]
            if not lo <= obs <= hi:
                raise TuningError(
                    f"The observed angle of {name} (set point + deviation = {math.degrees(obs):.1f} deg) "
                    f"is outside its range of motion ({math.degrees(lo):.0f} to {math.degrees(hi):.0f} deg)."
                )
    return qd, dev


def calibration_members(dev):
    """{orientation key: (23,) bool mask of the DOFs tuned there}."""
    tuned = [d is not None for d in dev]
    return {
        key: np.array([tuned[i] and calibration_of(n) == key for i, n in enumerate(DOF_NAMES)])
        for key in paper_data.TUNED_IN
    }


def calibration_gravity(key, side):
    """Gravity (m/s^2, forearm frame) of a calibration orientation for this side."""
    inc, rot = (math.radians(x) for x in paper_data.CALIBRATION_ORIENTATIONS_DEG[key])
    if side == "left":
        rot = -rot
    return gravity_vector(inc, rot) * paper_data.GRAVITY_M_S2


def cannot_produce(name, travel, key, tau, tau_max):
    where = key.replace("_", " ")
    if abs(tau) < MIN_TORQUE_FRACTION * tau_max:
        why = f"gravity exerts almost no torque on it there ({tau:+.2g} N m)"
    else:
        why = f"gravity pulls it the other way there ({tau:+.2g} N m)"
    return (
        f"Gravity cannot produce the deviation of {name} ({math.degrees(travel):+.1f} deg) "
        f"in the '{where}' calibration orientation: {why}."
    )


def max_gravity_torque(tree, q):
    """Largest gravity torque each joint could feel at pose q, over all gravity directions."""
    return np.linalg.norm(tree.torque_levers(q), axis=-1) * paper_data.GRAVITY_M_S2


def untuned_stiffness(tree, qd, ks, tuned):
    ks = ks.copy()
    tau_max = max_gravity_torque(tree, qd)[0]
    partner = {f"{f}_mcp_abduction": f"{f}_mcp_flexion" for f in FINGERS}
    partner["thumb_cmc_rotation"] = "thumb_cmc_flexion"
    for i, name in enumerate(DOF_NAMES):
        if tuned[i]:
            continue
        floor = ks[DOF_INDEX[partner[name]]] if name in partner else float(np.median(ks[tuned])) if tuned.any() else 1.0
        ks[i] = max(tau_max[i] / UNTUNED_MAX_DEFLECTION, floor)
    return ks


def calibration_residuals(hand, observed, members):
    """Free steady state in each calibration orientation minus the observed angles (degrees)."""
    tree = hand.tree
    args, kwargs = hand.statics_args()
    out = {}
    for key, mask in members.items():
        if not mask.any():
            continue
        G = calibration_gravity(key, hand.side)
        q = equilibrium(tree, G, *args, q0=np.asarray(hand.set_points), **kwargs)[0][0]
        for i in np.nonzero(mask)[0]:
            out[DOF_NAMES[i]] = float(np.degrees(q[i] - observed[i]))
    return out
