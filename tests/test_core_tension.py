"""Tension: the muscles hold the keyed pose and release it into relaxation (core, no Blender)."""

import math

import numpy as np
import pytest

from relaxed_hand_addon import core
from relaxed_hand_addon.core import pipeline
from relaxed_hand_addon.core.forearm import forearm_rotation, gravity_vector, orientation
from relaxed_hand_addon.core.hand.dofs import DOF_INDEX, FINGERS
from relaxed_hand_addon.core.hand import paper_data
from relaxed_hand_addon.core.physics import muscles
from relaxed_hand_addon.core.steps import run_to_end

FLEXIONS = [DOF_INDEX[f"{f}_{j}_flexion"] for f in FINGERS for j in ("mcp", "pip", "dip")]
ORIENTATIONS = {"palm down": (0.0, 0.0), "hanging": (-math.pi / 2, 0.0)}


def fist(hand):
    """A loose fist, as the paper's subjects curled it for Table 1 (and the damping fit keys it):
    every finger flexion halfway from its rest angle to its range's end, the thumb tucked."""
    from relaxed_hand_addon.core.tuning.damping import LOOSE_FIST_FRACTION

    qd = np.array(hand.set_points, dtype=float)
    q = qd.copy()
    hi = np.array(hand.ranges)[:, 1]
    q[FLEXIONS] = qd[FLEXIONS] + LOOSE_FIST_FRACTION * (hi - qd)[FLEXIONS]
    q[DOF_INDEX["thumb_mcp_flexion"]] = math.radians(40.0)
    q[DOF_INDEX["thumb_ip_flexion"]] = math.radians(35.0)
    return q


def track(n, fps, inc, rot, tension, keys):
    R = np.repeat(forearm_rotation(inc, rot)[None], n, axis=0)
    return pipeline.Track(np.arange(n), np.arange(n) / fps, np.zeros((n, 3)), R,
                          np.broadcast_to(tension, (n, 23)).copy(), np.broadcast_to(keys, (n, 23)).copy())


def dynamic(hand, km, tr, fps):
    return run_to_end(pipeline.simulate_track_steps(hand, tr, fps=fps, guess=km.lookup))


@pytest.mark.parametrize("where", sorted(ORIENTATIONS))
def test_a_held_fist_keeps_its_keys_in_both_modes(physio_right, physio_model, where):
    hand, km = physio_right, physio_model
    inc, rot = ORIENTATIONS[where]
    keys = fist(hand)
    fps, n = 24.0, 36
    tr = track(n, fps, inc, rot, np.ones(23), keys)
    kinematic = pipeline.kinematic_angles(km, tr.rotations, tr.tension, tr.keys)
    simulated = dynamic(hand, km, tr, fps)
    relaxed = km.lookup(inc, rot)
    for q in (kinematic[-1], simulated[-1]):
        err = np.degrees(np.abs(q - keys))[FLEXIONS]
        assert err.max() < 5.0, err
        assert err.max() > 0.05  # it does sag a little under gravity
    # The hand held really is far from its relaxed pose (the test is not trivially met).
    assert np.degrees(np.max(np.abs(relaxed - keys)[FLEXIONS])) > 25.0
    assert np.degrees(np.max(np.abs(simulated[-1] - kinematic[-1]))) < 0.5


def _settle_time(times, q, q_end, watched, released_at):
    """5 % settling time after ``released_at``, as the damping fit measures Table 1's times."""
    err = np.linalg.norm((q - q_end)[:, watched], axis=1)
    after = times >= released_at - 1e-9
    err0 = err[after][0]
    outside = np.nonzero(after & (err > 0.05 * err0))[0]
    k = outside[-1]
    assert k < len(err) - 1, "never settled"
    frac = (err[k] - 0.05 * err0) / (err[k] - err[k + 1])
    return times[k] + frac * (times[k + 1] - times[k]) - released_at


RELEASES = {
    # Table 1 test: (calibration orientation, held groups, watched DOFs, keyed pose of the watched)
    "fingers": ("hanging", ("index", "middle", "ring", "little"), FLEXIONS),
    "wrist_flexion": ("palm_down", ("wrist",), [DOF_INDEX["wrist_flexion"]]),
    "wrist_deviation": ("thumb_up", ("wrist",), [DOF_INDEX["wrist_deviation"]]),
}


@pytest.mark.parametrize("test", sorted(RELEASES))
def test_a_release_relaxes_in_table_1s_time(physio_right, physio_model, test):
    """Tension keyed from 1 to 0 in one frame: the hand falls into its relaxed pose in the time
    Table 1 measured (within its spread), the kinematic hand is relaxed from the next frame on."""
    hand, km = physio_right, physio_model
    where, groups, watched = RELEASES[test]
    inc, rot = (math.radians(x) for x in paper_data.CALIBRATION_ORIENTATIONS_DEG[where])
    keys = fist(hand) if test == "fingers" else np.array(km.lookup(inc, rot))
    if test != "fingers":
        keys[watched] = 0.0  # the wrist held straight, as the subjects held it
    hold = np.array([1.0 if g in groups else 0.0 for g in muscles.HOLD_GROUPS])
    fps, n, release = 200.0, 400, 100  # 5 ms frames: held 0.5 s, then 1.5 s relaxed
    tension = np.ones(n)
    tension[release:] = 0.0
    t = muscles.dof_tension(tension, np.broadcast_to(hold, (n, 6)))
    tr = track(n, fps, inc, rot, t, keys)
    q = dynamic(hand, km, tr, fps)
    relaxed = km.lookup(inc, rot)
    measured = _settle_time(tr.times, q, relaxed, watched, tr.times[release - 1])
    target, spread = paper_data.TABLE1_RELAXATION_S[test][:2]
    assert abs(measured - target) <= spread, (measured, target, spread)
    assert np.degrees(np.max(np.abs(q[-1] - relaxed))) < 1.0
    kinematic = pipeline.kinematic_angles(km, tr.rotations, tr.tension, tr.keys)
    assert np.degrees(np.max(np.abs(kinematic[release:] - relaxed))) < 0.5
    assert np.degrees(np.max(np.abs(kinematic[release - 1] - relaxed)[watched])) > 10.0


def test_a_ramped_release_is_smooth_and_tension_zero_is_the_lookup(physio_right, physio_model):
    hand, km = physio_right, physio_model
    n = 40
    inc = np.linspace(-1.2, -0.5, n)  # the arm raised at a natural pace meanwhile (1 deg a frame)
    rot = np.linspace(-0.5, 0.2, n)
    R = np.array([forearm_rotation(a, b) for a, b in zip(inc, rot)])
    tension = np.clip(1.0 - (np.arange(n) - 5) / 12.0, 0.0, 1.0)  # 1 at frame 5, 0 at frame 17
    keys = np.broadcast_to(fist(hand), (n, 23))
    t = np.repeat(tension[:, None], 23, axis=1)
    q = pipeline.kinematic_angles(km, R, t, keys)
    steps = np.degrees(np.max(np.abs(np.diff(q, axis=0)), axis=1))
    assert steps.max() < 5.0, steps
    relaxed = km.lookup_many(*orientation(R))
    assert np.array_equal(q[tension == 0.0], relaxed[tension == 0.0])
    assert np.array_equal(pipeline.kinematic_angles(km, R, np.zeros((n, 23)), keys), relaxed)
    # Continuous at zero: a little tension moves the hand a little.
    little = pipeline.kinematic_angles(km, R[:3], np.full((3, 23), 1e-3), keys[:3])
    assert 0.0 < np.degrees(np.max(np.abs(little - relaxed[:3]))) < 1.0


def test_hold_per_part_points_an_index_on_a_loose_wrist(physio_right, physio_model):
    hand, km = physio_right, physio_model
    inc, rot = 0.3, 0.4
    keys = fist(hand)
    point = [DOF_INDEX[f"index_{j}_flexion"] for j in ("mcp", "pip", "dip")]
    keys[point] = np.radians([5.0, 5.0, 3.0])
    keys[DOF_INDEX["wrist_flexion"]] = math.radians(-40.0)
    hold = np.ones((1, 6))
    hold[0, muscles.HOLD_GROUPS.index("wrist")] = 0.0
    t = muscles.dof_tension(np.ones(1), hold)
    q = pipeline.kinematic_angles(km, forearm_rotation(inc, rot)[None], t, keys[None])[0]
    relaxed = km.lookup(inc, rot)
    assert np.degrees(np.max(np.abs(q - keys)[point])) < 5.0
    assert np.degrees(np.max(np.abs(q - keys)[FLEXIONS])) < 5.0
    # The loose wrist hangs near its relaxed angle (moved only by the fingers' tendons), far from its key.
    wrist = DOF_INDEX["wrist_flexion"]
    assert abs(math.degrees(q[wrist] - relaxed[wrist])) < 5.0
    assert abs(math.degrees(q[wrist] - keys[wrist])) > 20.0


@pytest.mark.parametrize("factor, passive", [(0.1, "physiological"), (0.1, "paper"), (3.0, "physiological")])
def test_tension_solves_on_tiny_and_huge_hands(factor, passive):
    """A Mixamo soldier imported at 0.18 m (a 1.9 cm hand) and a giant's hand: the tensed
    equilibrium converges with either passive model."""
    from relaxed_hand_addon.core.hand.geometry import scaled

    hand = core.tune(scaled(core.default_hand("right"), factor), passive=passive)
    keys = fist(hand)
    G = np.array([gravity_vector(a, b) for a, b in ((0.0, 0.0), (-1.5, 0.3), (1.2, 2.8))]) * 9.81
    relaxed = core.steady_states(hand, np.array([0.0, -1.5, 1.2]), np.array([0.0, 0.3, 2.8]))
    q = muscles.tensed_poses(hand, G, np.ones((3, 23)), np.broadcast_to(keys, (3, 23)), relaxed)
    assert np.all(np.isfinite(q))
    assert np.degrees(np.max(np.abs(q - keys)[:, FLEXIONS])) < 5.0, (factor, passive)


def test_the_muscles_model_is_the_relaxed_model_at_tension_zero(physio_right, physio_model):
    """A hand simulated with its muscles at tension 0 moves as the hand without them (the
    integrators differ only in taking the muscles' damping implicitly)."""
    hand, km = physio_right, physio_model
    fps, n = 24.0, 30
    inc = np.concatenate([np.linspace(-1.0, 0.5, 10), np.full(20, 0.5)])
    R = np.array([forearm_rotation(a, 0.3 * a) for a in inc])
    base = pipeline.Track(np.arange(n), np.arange(n) / fps, np.zeros((n, 3)), R)
    tensed = pipeline.Track(np.arange(n), np.arange(n) / fps, np.zeros((n, 3)), R, np.zeros((n, 23)),
                            np.zeros((n, 23)))
    a, b = dynamic(hand, km, base, fps), dynamic(hand, km, tensed, fps)
    assert np.degrees(np.max(np.abs(a - b))) < 1e-6


def test_hold_stiffness_is_what_the_docs_say(physio_right):
    m = muscles.hold_muscles(physio_right)
    wrist, index_mcp = DOF_INDEX["wrist_flexion"], DOF_INDEX["index_mcp_flexion"]
    assert 4.0 < m.stiffness[wrist] < 8.0 and 0.05 < m.stiffness[index_mcp] < 0.5
    assert np.all(m.stiffness >= np.asarray(physio_right.stiffness)) and np.all(m.damping > 0.0)
    # A held wrist is stiffer than a light (10 % MVC) grip makes it: tension 1 is a firm hold.
    ks_wrist = physio_right.stiffness[wrist]
    assert (ks_wrist + m.stiffness[wrist]) / ks_wrist > 1.0 + paper_data.HOLMES2015_WRIST_STIFFNESS_RISE_AT_10PCT_GRIP
    # The damping keeps the passive joint's damping ratio at the held stiffness.
    ks, kd = np.asarray(physio_right.stiffness), np.asarray(physio_right.damping)
    assert np.allclose((kd + m.damping) / np.sqrt(ks + m.stiffness), kd / np.sqrt(ks))


def test_tree_angles_of_inverts_body_frames(physio_right):
    tree = physio_right.tree
    rng = np.random.default_rng(3)
    lo, hi = np.array(physio_right.ranges).T
    q = lo + (hi - lo) * rng.random((20, 23))
    R = tree.body_frames(q)[0]
    known = np.array([len(j) > 0 for j in tree.body_joints])
    assert np.degrees(np.max(np.abs(tree.angles_of(R, known, np.zeros(23)) - q))) < 1e-8
    # A body not given keeps the fallback for its joints (and its children theirs).
    thumb = tree.body_names.index("thumb_metacarpal")
    known[thumb] = False
    got = tree.angles_of(R, known, np.full(23, 0.25))
    assert np.all(got[:, DOF_INDEX["thumb_cmc_flexion"]] == 0.25)
    assert np.degrees(np.max(np.abs(got - q)[:, FLEXIONS])) < 1e-8


def test_bad_tension_is_refused():
    with pytest.raises(core.TrajectoryError, match="keyed pose"):
        pipeline.Track(np.arange(2), np.arange(2) / 24.0, np.zeros((2, 3)), np.repeat(np.eye(3)[None], 2, 0),
                       np.zeros((2, 23)), None)
    with pytest.raises(core.TrajectoryError, match="NaN"):
        pipeline.Track(np.arange(2), np.arange(2) / 24.0, np.zeros((2, 3)), np.repeat(np.eye(3)[None], 2, 0),
                       np.full((2, 23), np.nan), np.zeros((2, 23)))
