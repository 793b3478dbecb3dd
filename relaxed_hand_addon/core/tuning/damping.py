"""Damping from timing ([NS06] 3.1, Table 1): kd = f * ks, one factor f per wrist DOF and one
for thumb and fingers, fitted so that the simulated release reaches the relaxed pose in
Table 1's time.

"Time to relaxed pose" is the 5 % settling time: from release until the motion
stays within 5 % of its travel of the final relaxed angle (for the fingers: of
the norm of the 12 finger flexion angles' distance to their relaxed angles).
The same for both passive models; ks is the physiological law's mid-range
stiffness K0 there.
"""

import math

import numpy as np

from ..errors import TuningError
from ..hand import mjcf, paper_data
from ..hand.dofs import DAMPING_GROUPS, DOF_INDEX, DOF_NAMES, FINGERS
from ..physics.statics import equilibrium
from .calibration import calibration_gravity

SETTLE_BAND = 0.05
FINGER_FLEXIONS = tuple(f"{f}_{j}_flexion" for f in FINGERS for j in ("mcp", "pip", "dip"))
LOOSE_FIST_FRACTION = 0.5  # loose fist: each finger flexion halfway from rest to its flexion limit


def paper_data_times(relaxation_times):
    times = {k: v[0] for k, v in paper_data.TABLE1_RELAXATION_S.items()}
    if relaxation_times:
        for k, v in relaxation_times.items():
            if k not in times:
                raise TuningError(f"Unknown relaxation time {k!r}; use wrist_flexion, wrist_deviation or fingers.")
            if not (math.isfinite(v) and 0.05 <= v <= 5.0):
                raise TuningError(f"The relaxation time of {k} must be between 0.05 and 5 s, not {v!r}.")
            times[k] = float(v)
    return times


def release_test(hand, test):
    """Start pose, final relaxed pose, gravity and watched DOFs of a release test."""
    qd = np.asarray(hand.set_points)
    ranges = np.asarray(hand.ranges)
    if test == "fingers":
        G = calibration_gravity("hanging", hand.side)
        held = np.array([n in FINGER_FLEXIONS for n in DOF_NAMES])
        start = qd + LOOSE_FIST_FRACTION * (ranges[:, 1] - qd)
    else:
        G = calibration_gravity("palm_down" if test == "wrist_flexion" else "thumb_up", hand.side)
        held = np.array([n == test for n in DOF_NAMES])
        start = qd.copy()  # the wrist held straight: its neutral angle is the set point 0
        start[DOF_INDEX[test]] = 0.0
    args, kwargs = hand.statics_args()
    q0 = equilibrium(hand.tree, G, *args, q0=np.where(held, start, qd), fixed=held, **kwargs)[0][0]
    q_end = equilibrium(hand.tree, G, *args, q0=q0, **kwargs)[0][0]
    return G, q0, q_end, held


def relaxation_time(hand, test, duration=3.0, release=None, sim=None):
    """Simulated time to relaxed pose (s) of a release test: 'wrist_flexion',
    'wrist_deviation' or 'fingers' (see the module doc for the definition).

    ``release`` (:func:`release_test`'s result) and ``sim`` (a fixed-forearm
    HandSim of this hand's geometry, set to its damping here) may be passed in
    by a caller that times the same test many times.
    """
    from ..physics.dynamics import HandSim

    G, q0, q_end, held = release_test(hand, test) if release is None else release
    if sim is None:
        sim = HandSim(hand, forearm="fixed")
    else:
        sim.set_damping(hand.damping)
    sim.set_gravity(G)
    sim.set_state(q0)
    err0 = float(np.linalg.norm((q0 - q_end)[held]))
    if err0 <= 0:
        return 0.0
    record_every = 2
    quiet = int(round(0.25 / (mjcf.TIMESTEP * record_every)))

    def settled(k, q):
        # Stop once the motion has stayed well inside the band for 0.25 s.
        if k < quiet:
            return False
        tail = np.linalg.norm((q[-quiet:] - q_end)[:, held], axis=1)
        return bool(np.all(tail < 0.5 * SETTLE_BAND * err0))

    t, q = sim.run_released(duration, record_every=record_every, stop=settled)
    err = np.linalg.norm((q - q_end)[:, held], axis=1)
    outside = np.nonzero(err > SETTLE_BAND * err0)[0]
    if len(outside) == 0:
        return 0.0
    k = outside[-1]
    if k == len(err) - 1:
        return math.inf  # never settled within the window
    # Linear interpolation of the band crossing between the two samples.
    e1, e2 = err[k], err[k + 1]
    frac = (e1 - SETTLE_BAND * err0) / (e1 - e2) if e1 != e2 else 0.0
    return float(t[k] + frac * (t[k + 1] - t[k]))


class Stopped(Exception):
    """The caller asked the damping fit to stop (its ``stop`` event was set)."""


def fit_damping_factors(hand, targets, tolerance=0.002, stop=None):
    """Fit the three damping factors (s) to the target relaxation times.

    Each factor is searched on the overdamped side, where the settling time
    grows monotonically with damping; two passes absorb the small coupling
    between the wrist and finger releases.  Returns (factors, simulated times).
    ``stop``: a threading.Event; once set, the fit raises Stopped before its next
    simulated release (for a build cancelled meanwhile).
    """
    from ..physics.dynamics import HandSim

    factors = {g: 0.2 for g in DAMPING_GROUPS}
    test_of = {"wrist_flexion": "wrist_flexion", "wrist_deviation": "wrist_deviation", "hand": "fingers"}
    # The release tests' start and end poses are statics (no damping), and one
    # compiled model serves every trial: only its damping changes.
    releases = {test: release_test(hand, test) for test in test_of.values()}
    sim = HandSim(hand, forearm="fixed")

    def timed(trial, test, duration=3.0):
        if stop is not None and stop.is_set():
            raise Stopped()
        return relaxation_time(hand.with_damping_factors(trial), test, duration, releases[test], sim)

    for _pass in range(2):
        for group, test in test_of.items():
            target = targets[test]

            def settle(f):
                trial = dict(factors)
                trial[group] = f
                return timed(trial, test, duration=max(3.0, 4 * target))

            if _pass == 0:
                f_lo, f_hi, s_lo, s_hi = _bracket(settle, target, test)
            else:
                # The second pass starts from the first's factor, which the others' changes
                # move only a little: often already within the tolerance, else bracketed
                # in 10 % steps from there.
                s = settle(factors[group])
                if abs(s - target) < tolerance:
                    continue
                f_lo, f_hi, s_lo, s_hi = _bracket(settle, target, test, (factors[group], s), step=1.1)
            # Illinois regula falsi on the monotone bracket.
            side = 0
            f, s = f_lo, s_lo
            for _ in range(40):
                f = f_hi - (s_hi - target) * (f_hi - f_lo) / (s_hi - s_lo)
                s = settle(f)
                if abs(s - target) < tolerance:
                    break
                if s > target:
                    f_hi, s_hi = f, s
                    if side == -1:
                        s_lo = target + (s_lo - target) / 2
                    side = -1
                else:
                    f_lo, s_lo = f, s
                    if side == 1:
                        s_hi = target + (s_hi - target) / 2
                    side = 1
            factors[group] = float(f)
    measured = {test: timed(factors, test) for test in test_of.values()}
    return factors, measured


def _bracket(settle, target, test, start=None, step=None):
    """(f_lo, f_hi, s_lo, s_hi) with settle(f_lo) < target < settle(f_hi), on the overdamped side.

    ``start``: (factor, its settling time) to search from (default: half the target, in steps
    of 2 up or 1.5 down); ``step``: the factor between trials both ways."""
    up, down = (2.0, 1.5) if step is None else (step, step)
    if start is None:
        f = max(target / 2.0, 1e-3)
        s = settle(f)
    else:
        f, s = start
    if s < target:
        while s < target:
            f_prev, s_prev = f, s
            f *= up
            s = settle(f)
            if f > 1e3:
                raise TuningError(f"Could not fit the {test.replace('_', ' ')} damping to {target:.2f} s.")
        return f_prev, f, s_prev, s
    # Too slow: less damping, until fast enough -- unless the time starts to grow
    # again (under-damped ringing), in which case the target is out of reach.
    while True:
        f_prev, s_prev = f, s
        f /= down
        s = settle(f)
        if s < target:
            return f, f_prev, s, s_prev
        if s > s_prev or f < 1e-5:
            raise TuningError(
                f"The {test.replace('_', ' ')} cannot relax as fast as {target:.2f} s with this hand "
                f"(fastest about {min(s, s_prev):.2f} s)."
            )
