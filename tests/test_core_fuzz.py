"""Fuzzing the tuning inputs: every case ends in a valid model or one clear sentence."""

import math

import numpy as np

from relaxed_hand_addon import core
from relaxed_hand_addon.core.hand import paper_data
from relaxed_hand_addon.core.hand.dofs import DOF_INDEX, calibration_of, default_deviations, default_rest_angles

TUNED = [n for n in core.DOF_NAMES if calibration_of(n)]


def random_case(rng):
    """Set points and deviations inside and outside physiological ranges."""
    qd = np.array(default_rest_angles())
    dev = default_deviations()
    for name in rng.choice(core.DOF_NAMES, size=rng.integers(1, 6), replace=False):
        i = DOF_INDEX[name]
        lo, hi = core.joint_range(name)
        qd[i] = rng.uniform(lo - 0.3, hi + 0.3) if rng.random() < 0.3 else rng.uniform(lo, hi)
    for name in rng.choice(TUNED, size=rng.integers(1, 6), replace=False):
        i = DOF_INDEX[name]
        if rng.random() < 0.25:
            dev[i] = math.radians(rng.uniform(-60, 60))  # anything, wrong signs included
        else:
            dev[i] = dev[i] * rng.uniform(0.3, 1.7)  # a different subject
    return qd.tolist(), dev


def check_valid(hand):
    ks = np.asarray(hand.stiffness)
    assert np.all(np.isfinite(ks)) and np.all(ks > 0) and np.all(np.asarray(hand.damping) >= 0)
    q = core.steady_states(hand, np.array([-1.5, 0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.57, 3.0]))
    lo, hi = np.asarray(hand.ranges).T
    assert np.all(np.isfinite(q))
    assert np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9)


def test_tuning_fuzz():
    rng = np.random.default_rng(1000)
    geometries = [core.default_hand("right"), core.default_hand("left"), core.default_hand("right", 0.15)]
    valid = errors = 0
    for n in range(240):
        geometry = geometries[n % 3]
        qd, dev = random_case(rng)
        try:
            hand = core.tune(geometry, set_points=qd, deviations=dev, fit_damping=False, passive="paper")
        except core.RelaxedHandError as exc:
            msg = str(exc)
            assert msg and msg.endswith(".") and "\n" not in msg and len(msg) < 400, msg
            assert any(n in msg for n in core.DOF_NAMES) or "converge" in msg, msg
            errors += 1
            continue
        check_valid(hand)
        valid += 1
    assert valid + errors == 240 and valid > 20 and errors > 20, (valid, errors)  # both outcomes exercised


def test_fuzzed_models_fit_their_damping():
    rng = np.random.default_rng(7)
    done = 0
    while done < 3:
        qd, dev = random_case(rng)
        try:
            hand = core.tune(core.default_hand("right"), set_points=qd, deviations=dev, passive="paper")
        except core.RelaxedHandError as exc:
            assert str(exc).endswith(".")
            continue
        check_valid(hand)
        for test, target in hand.report["relaxation_time_target_s"].items():
            assert abs(hand.report["relaxation_time_simulated_s"][test] - target) < 0.02
        done += 1


def test_paper_table_is_consistent():
    # Every deviation in Table 2 keeps the observed angle inside its range of motion.
    for name, (rest, dev) in paper_data.TABLE2_DEG.items():
        lo, hi = (math.degrees(x) for x in core.joint_range(name))
        assert lo <= rest <= hi
        if dev is not None:
            assert lo <= rest + dev <= hi
