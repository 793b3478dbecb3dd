"""Tuning (paper 3.1): stiffness from statics, damping from Table 1 timings, clear errors."""

import json
import math

import numpy as np
import pytest

from relaxed_hand_addon import core
from relaxed_hand_addon.core.hand import paper_data
from relaxed_hand_addon.core import tuning
from relaxed_hand_addon.core.hand.dofs import DOF_INDEX, calibration_of


def observed_deg(name):
    rest, dev = paper_data.TABLE2_DEG[name]
    return rest + dev


@pytest.mark.parametrize("fixture", ["right_hand", "left_hand"])
def test_free_steady_state_reproduces_every_observed_angle(fixture, request):
    hand = request.getfixturevalue(fixture)
    sign = 1 if hand.side == "right" else -1
    worst = 0.0
    for key, names in paper_data.TUNED_IN.items():
        inc, rot = (math.radians(x) for x in paper_data.CALIBRATION_ORIENTATIONS_DEG[key])
        q = core.steady_state(hand, inc, sign * rot)
        for n in names:
            err = abs(math.degrees(q[DOF_INDEX[n]]) - observed_deg(n))
            worst = max(worst, err)
            assert err < 0.25, (key, n, err)
    assert hand.report["max_calibration_residual_deg"] < 0.25
    assert worst < 0.25


def test_stiffness_is_positive_and_finite(right_hand):
    ks = np.asarray(right_hand.stiffness)
    assert np.all(np.isfinite(ks)) and np.all(ks > 0)
    # The set points are the paper's rest pose.
    for n, (rest, _) in paper_data.TABLE2_DEG.items():
        assert math.degrees(right_hand.set_points[DOF_INDEX[n]]) == pytest.approx(rest)


def test_untuned_dofs_follow_the_documented_rule(right_hand):
    ks = np.asarray(right_hand.stiffness)
    for f in core.FINGERS:
        assert ks[DOF_INDEX[f"{f}_mcp_abduction"]] >= ks[DOF_INDEX[f"{f}_mcp_flexion"]]
    assert ks[DOF_INDEX["thumb_cmc_rotation"]] >= ks[DOF_INDEX["thumb_cmc_flexion"]]
    # Their largest gravity deflection from the rest pose stays about 2 degrees or less.
    worst = 0.0
    rng = np.random.default_rng(5)
    v = rng.normal(size=(200, 3))
    v /= np.linalg.norm(v, axis=1)[:, None]
    q = core.steady_states(right_hand, np.arcsin(v[:, 2]), np.arctan2(v[:, 1], v[:, 0]))
    for n in ["index_mcp_abduction", "little_mcp_abduction", "thumb_cmc_rotation"]:
        i = DOF_INDEX[n]
        worst = max(worst, np.degrees(np.max(np.abs(q[:, i] - right_hand.set_points[i]))))
    assert worst < 4.0


@pytest.mark.parametrize("test,key", [("wrist_flexion", "wrist_flexion"), ("wrist_deviation", "wrist_deviation"),
                                      ("fingers", "fingers")])
def test_relaxation_times_match_table_1(right_hand, test, key):
    target = paper_data.TABLE1_RELAXATION_S[key][0]
    measured = tuning.relaxation_time(right_hand, test)
    assert abs(measured - target) < 0.02, (test, measured)
    assert abs(right_hand.report["relaxation_time_simulated_s"][test] - target) < 0.02


def test_damping_factors_are_fitted_not_copied(right_hand):
    f = right_hand.damping_factors
    assert set(f) == {"wrist_flexion", "wrist_deviation", "hand"}
    lo, hi = paper_data.PAPER_DAMPING_FACTOR_RANGE
    for v in f.values():
        assert 0 < v < lo  # seconds here, not SD/Fast's 5-7
    kd, ks = np.asarray(right_hand.damping), np.asarray(right_hand.stiffness)
    assert kd[DOF_INDEX["wrist_flexion"]] == pytest.approx(f["wrist_flexion"] * ks[DOF_INDEX["wrist_flexion"]])
    assert kd[DOF_INDEX["index_pip_flexion"]] == pytest.approx(f["hand"] * ks[DOF_INDEX["index_pip_flexion"]])


def test_slower_target_needs_more_damping():
    hand = core.default_hand("right")
    slow = core.tune(hand, relaxation_times={"wrist_flexion": 0.8}, passive="paper")
    fast = core.tune(hand, relaxation_times={"wrist_flexion": 0.3}, passive="paper")
    assert slow.damping_factors["wrist_flexion"] > fast.damping_factors["wrist_flexion"]
    assert abs(slow.report["relaxation_time_simulated_s"]["wrist_flexion"] - 0.8) < 0.02


def test_report_is_json_serialisable(right_hand):
    text = json.dumps(right_hand.report)
    back = json.loads(text)
    assert back["damping_factors_s"] == right_hand.damping_factors
    assert back["hand_mass_kg"] > 0.3
    again = core.TunedHand.from_dict(json.loads(json.dumps(right_hand.to_dict())))
    assert again.stiffness == right_hand.stiffness


def test_wrong_sign_deviation_names_the_dof():
    with pytest.raises(core.TuningError, match="wrist_flexion") as e:
        core.tune(core.default_hand("right"), deviations={"wrist_flexion": math.radians(-22)}, fit_damping=False, passive="paper")
    assert "other way" in str(e.value)


def test_deviation_gravity_barely_touches_is_refused():
    # Hanging straight, a straight finger's MCP feels almost no gravity torque.
    sp = {"index_mcp_flexion": 0.0, "index_pip_flexion": 0.0, "index_dip_flexion": 0.0}
    with pytest.raises(core.TuningError, match="index_(mcp|pip|dip)_flexion"):
        core.tune(core.default_hand("right"), set_points=sp,
                  deviations={"index_mcp_flexion": math.radians(5), "index_pip_flexion": math.radians(5),
                              "index_dip_flexion": math.radians(5)}, fit_damping=False, passive="paper")


def test_out_of_range_inputs_are_refused():
    with pytest.raises(core.TuningError, match="thumb_ip_flexion.*range"):
        core.tune(core.default_hand("right"), set_points={"thumb_ip_flexion": math.radians(120)}, fit_damping=False, passive="paper")
    with pytest.raises(core.TuningError, match="observed angle of index_pip_flexion"):
        core.tune(core.default_hand("right"), deviations={"index_pip_flexion": math.radians(-80)}, fit_damping=False, passive="paper")
    with pytest.raises(core.TuningError, match="too small"):
        core.tune(core.default_hand("right"), deviations={"wrist_flexion": 0.0}, fit_damping=False, passive="paper")
    with pytest.raises(core.TuningError, match="Unknown DOF"):
        core.tune(core.default_hand("right"), set_points={"pinky_tip": 0.1}, fit_damping=False, passive="paper")


def test_calibration_of_every_tuned_dof():
    tuned = [n for n in core.DOF_NAMES if calibration_of(n)]
    assert len(tuned) == 18
    assert calibration_of("index_mcp_abduction") is None and calibration_of("thumb_cmc_rotation") is None


def test_penalty_limit_mode_tunes_and_respects_limits():
    hand = core.tune(core.default_hand("right"), limit_mode="penalty", fit_damping=False, passive="paper")
    assert hand.report["max_calibration_residual_deg"] < 0.25
    q = core.steady_state(hand, math.radians(40), math.pi)
    lo = np.asarray(hand.ranges)[:, 0]
    # Penalty springs (k_lim = 100 ks) let a joint sink slightly past its limit.
    assert np.degrees(np.max(lo - q)) < 1.0


def test_stiffness_scale():
    hand = core.tune(core.default_hand("right"), fit_damping=False, passive="paper")
    stiff = core.scaled_stiffness(hand, wrist=3.0)
    i = DOF_INDEX["wrist_flexion"]
    assert stiff.stiffness[i] == pytest.approx(3 * hand.stiffness[i])
    sag = math.degrees(core.steady_state(hand, 0.0, 0.0)[i])
    sag3 = math.degrees(core.steady_state(stiff, 0.0, 0.0)[i])
    assert sag == pytest.approx(22.0, abs=0.25) and 5.0 < sag3 < 12.0
    with pytest.raises(core.TuningError, match="wrist stiffness scale"):
        core.scaled_stiffness(hand, wrist=0.0)
