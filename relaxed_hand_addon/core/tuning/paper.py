"""The paper's stiffness ([NS06] 3.1, eq. 4): linear springs solved from statics.

At the observed pose of a DOF's calibration orientation the spring balances
gravity, ``ks (theta_obs - theta_d) = tau_g``.  tau_g depends on the DOFs
tuned in other orientations (the wrist angle when the hand hangs, say), so the
whole set is solved as a fixed point: hold each orientation's tuned DOFs at
their observed angles, let the others settle with the current stiffness, read
tau_g, update ks, repeat.  At convergence the *free* steady state of each
orientation reproduces every observed angle tuned there.

Untuned DOFs (MCP abduction, thumb CMC rotation; not tuned in [NS06]) get the
stiffness that keeps their largest possible gravity deflection at the rest
pose to ``UNTUNED_MAX_DEFLECTION``, and never less than the stiffness of the
flexion DOF beside them (the finger's MCP flexion, the thumb's CMC flexion).
"""

import numpy as np

from ..errors import TuningError
from ..hand.dofs import DOF_NAMES
from ..physics.statics import equilibrium
from .calibration import (MIN_DEVIATION, MIN_TORQUE_FRACTION, calibration_gravity, cannot_produce,
                          max_gravity_torque, untuned_stiffness)


def paper_stiffness(tree, qd, observed, tuned, members, ranges, limit_mode, limit_stiffness_ratio, side):
    """The stiffness (23,) that makes every calibration orientation rest at its observed
    angles, and the fixed point's iteration count."""
    orientations = {key: calibration_gravity(key, side) for key in members}
    ks = _initial_stiffness(tree, qd, observed, tuned)
    iterations = 0
    for iterations in range(1, 201):
        new = ks.copy()
        for key, G in orientations.items():
            fixed = members[key]
            if not fixed.any():
                continue
            q0 = np.where(fixed, observed, qd)
            k_lim = ks * limit_stiffness_ratio
            q, ok, _ = equilibrium(tree, G, qd, ks, ranges, limit_mode, k_lim, q0=q0, fixed=fixed)
            tau = tree.gravity_torques(q, G)[0]
            tau_max = max_gravity_torque(tree, q)[0]
            for i in np.nonzero(fixed)[0]:
                travel = observed[i] - qd[i]
                if tau[i] * travel <= 0 or abs(tau[i]) < MIN_TORQUE_FRACTION * tau_max[i]:
                    raise TuningError(cannot_produce(DOF_NAMES[i], travel, key, tau[i], tau_max[i]))
                new[i] = tau[i] / travel
        new = untuned_stiffness(tree, qd, new, tuned)
        change = np.max(np.abs(new - ks) / ks)
        ks = new
        if change < 1e-12:
            break
    else:
        raise TuningError("The stiffness tuning did not converge; check the set points and deviations.")
    if not np.all(np.isfinite(ks)) or np.any(ks <= 0):
        raise TuningError("The tuning produced a non-positive stiffness; check the set points and deviations.")
    return ks, iterations


def _initial_stiffness(tree, qd, observed, tuned):
    tau_max = max_gravity_torque(tree, qd)[0]
    ks = np.where(tuned, tau_max / np.maximum(np.abs(observed - qd), MIN_DEVIATION), 1.0)
    return untuned_stiffness(tree, qd, np.maximum(ks, 1e-6), tuned)


