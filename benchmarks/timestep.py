"""What the fixed internal step costs in accuracy (``make bench``: ``core.timestep``).

The dynamic runs use one fixed MuJoCo step (``core.hand.mjcf.TIMESTEP``).  This runs the same
shots at several steps against a 0.25 ms reference, on the default hand as tuned with the
shipped step: the largest angle difference over the shot, the relaxation times of Table 1's
release tests, how far a finger resting on its range end sits past it, and the cost of a
simulated second.  The step is the module's constant; it is set for each run here and put back.
"""

import contextlib
import dataclasses
import math
import time

import numpy as np

from relaxed_hand_addon import core
from relaxed_hand_addon.core.hand import mjcf
from relaxed_hand_addon.core.rotations import matrix_to_quat
from relaxed_hand_addon.core.tuning.damping import relaxation_time

REFERENCE_S = 0.00025
STEPS_S = (0.001, 0.002, 0.0025, 0.004)


@contextlib.contextmanager
def internal_step(dt):
    saved = mjcf.TIMESTEP, mjcf.LIMIT_SOLREF
    mjcf.TIMESTEP, mjcf.LIMIT_SOLREF = dt, (2 * dt, saved[1][1])
    try:
        yield
    finally:
        mjcf.TIMESTEP, mjcf.LIMIT_SOLREF = saved


def _shot(inclination, rotation, t):
    R = core.forearm_rotation(inclination, rotation)
    return t, 0.26 * R[:, :, 0], matrix_to_quat(R)


def shots():
    """name -> (times, wrist positions, forearm quaternions) at 24 fps."""
    t = np.arange(0.0, 10.0, 1.0 / 24.0)
    fast = np.arange(0.0, 10.0 / 3.0, 1.0 / 24.0)
    flick = np.arange(0.0, 2.0, 1.0 / 24.0)
    s = np.clip(flick / 0.2, 0.0, 1.0)
    s = s * s * (3.0 - 2.0 * s)  # a 90-degree raise with a 57-degree roll in 0.2 s, then a hold
    return {
        "gesture_10s": _shot(0.9 * np.sin(1.3 * t) - 0.3, 2.0 * np.sin(0.7 * t), t),
        "gesture_3x_speed": _shot(0.9 * np.sin(3.9 * fast) - 0.3, 2.0 * np.sin(2.1 * fast), fast),
        "flick_90deg_in_0.2s": _shot(-0.2 + 1.57 * s, 1.0 * s, flick),
    }


def _resting_on_limit(hand):
    """Degrees past its range of the joint deepest past one, palm up with the forearm raised
    45 degrees and held 3 s (the paper's hand lies on its extension limits there)."""
    t = np.arange(0.0, 3.0, 1.0 / 24.0)
    _, p, q = _shot(np.full(len(t), math.radians(45)), np.full(len(t), math.pi), t)
    Q = core.simulate(hand, t, p, q)
    lo, hi = np.asarray(hand.ranges).T
    return float(np.degrees(np.max(np.maximum(lo - Q[-1], Q[-1] - hi))))


def _fresh(hand):
    """The same tuned hand without its compiled MuJoCo models: a tuned hand compiles each model
    once and keeps it (:meth:`TunedHand.compiled`), with the step in force then, so a hand
    simulated at another step must compile its models again under that step."""
    return dataclasses.replace(hand)


def timestep_benchmarks():
    tuned = {passive: core.tune(core.default_hand("right"), passive=passive) for passive in ("physiological", "paper")}
    cases = shots()
    reference = {}
    with internal_step(REFERENCE_S):
        hand = _fresh(tuned["physiological"])
        for name, (t, p, q) in cases.items():
            reference[name] = core.simulate(hand, t, p, q)
    out = {"shipped_step_ms": mjcf.TIMESTEP * 1e3, "reference_step_ms": REFERENCE_S * 1e3}
    for dt in (REFERENCE_S,) + STEPS_S:
        row = {}
        with internal_step(dt):
            hand, paper = _fresh(tuned["physiological"]), _fresh(tuned["paper"])
            for name, (t, p, q) in cases.items():
                begin = time.perf_counter()
                Q = core.simulate(hand, t, p, q)
                seconds = time.perf_counter() - begin
                row[name] = {"max_error_deg": float(np.degrees(np.abs(Q - reference[name]).max())),
                             "realtime_factor": float((t[-1] - t[0]) / seconds)}
            row["relaxation_s"] = {test: relaxation_time(hand, test)
                                   for test in ("wrist_flexion", "wrist_deviation", "fingers")}
            row["paper_model_past_range_at_rest_deg"] = _resting_on_limit(paper)
        out[f"{dt * 1e3:g}_ms"] = row
    return out


if __name__ == "__main__":
    import json

    print(json.dumps(timestep_benchmarks(), indent=2))
