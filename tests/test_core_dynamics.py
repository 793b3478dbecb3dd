"""Dynamic simulation: the forearm's motion reaches the hand; fixed timestep; stability."""

import numpy as np
import pytest

from relaxed_hand_addon import core
from relaxed_hand_addon.core.rotations import matrix_to_quat

WRIST = core.DOF_NAMES.index("wrist_flexion")
FINGERS = [core.DOF_NAMES.index(f"{f}_{j}_flexion") for f in core.FINGERS for j in ("mcp", "pip", "dip")]


def arm_path(fps, duration, inclination, rotation, forearm_length=0.26):
    """Keys of an arm motion: inclination(t), rotation(t) callables -> times, wrist positions, quaternions."""
    t = np.arange(0.0, duration + 1e-9, 1.0 / fps)
    R = core.forearm_rotation(inclination(t), rotation(t))
    return t, forearm_length * R[:, :, 0], matrix_to_quat(R)


def pitch_and_stop(t):
    # Hold, pitch up at 3 rad/s for 0.3 s, stop dead, hold.
    return np.clip((t - 0.3) * 3.0, 0.0, 0.9) - 0.45


def test_starts_at_and_holds_the_static_equilibrium(right_hand):
    t, p, q = arm_path(24, 1.0, lambda t: np.full_like(t, -0.4), lambda t: np.full_like(t, 0.7))
    out = core.simulate(right_hand, t, p, q)
    ref = core.steady_state(right_hand, -0.4, 0.7)
    assert out.shape == (len(t), 23)
    assert np.degrees(np.max(np.abs(out - ref))) < 0.05


def test_sudden_stop_swings_the_hand_then_it_settles(right_hand):
    t, p, q = arm_path(60, 2.0, pitch_and_stop, lambda t: np.zeros_like(t))
    out = core.simulate(right_hand, t, p, q)
    static = core.steady_states(right_hand, pitch_and_stop(t), np.zeros_like(t))
    lag = np.degrees(np.abs(out - static))
    moving = (t > 0.35) & (t < 0.7)
    after = t > 0.6 + 0.6
    assert lag[moving][:, WRIST].max() > 3.0  # the wrist lags and swings
    assert lag[moving][:, FINGERS].max() > 1.0  # so do the fingers
    assert lag[after].max() < 1.0  # within 0.6 s of the stop, back to the relaxed pose


def test_mocap_free_drive_transmits_inertia(right_hand):
    # The same motion done 100x slower shows no lag: the swing above is inertia.
    slow = lambda t: np.clip((t - 0.3) * 0.03, 0.0, 0.9) - 0.45  # noqa: E731
    t, p, q = arm_path(24, 4.0, slow, lambda t: np.zeros_like(t))
    out = core.simulate(right_hand, t, p, q)
    static = core.steady_states(right_hand, slow(t), np.zeros_like(t))
    assert np.degrees(np.abs(out - static)).max() < 0.3


def test_frame_rate_does_not_change_the_result(right_hand):
    results = {}
    for fps in (24, 30, 60):
        # A smooth but brisk gesture (peak 1.5 rad/s pitch, 1.6 rad/s roll).
        t, p, q = arm_path(fps, 1.6, lambda t: 0.5 * np.sin(3 * t), lambda t: 0.8 * np.sin(2 * t))
        results[fps] = (t, core.simulate(right_hand, t, p, q))
    common = np.arange(0.0, 1.6, 0.1)
    for fps, (t, out) in results.items():
        for j in range(23):
            a = np.interp(common, t, out[:, j])
            b = np.interp(common, results[60][0], results[60][1][:, j])
            assert np.degrees(np.max(np.abs(a - b))) < 1.0, (fps, core.DOF_NAMES[j])


def test_stable_at_20_rad_per_second(right_hand):
    # Forearm spinning about its own axis at 20 rad/s, then stopping dead.
    spin = lambda t: np.where(t < 1.0, 20.0 * t, 20.0)  # noqa: E731
    t, p, q = arm_path(60, 1.5, lambda t: np.full_like(t, 0.2), spin)
    out = core.simulate(right_hand, t, p, q)
    assert np.all(np.isfinite(out))
    lo, hi = np.asarray(right_hand.ranges).T
    assert np.degrees(np.max(lo - out)) < 0.5 and np.degrees(np.max(out - hi)) < 0.5


@pytest.mark.parametrize(
    "times,positions,quats,match",
    [
        ([0.0], [[0, 0, 0]], [[1, 0, 0, 0]], "at least two"),
        ([0.0, 0.1], [[0, 0, 0]], [[1, 0, 0, 0], [1, 0, 0, 0]], "shape"),
        ([0.0, 0.0], [[0, 0, 0]] * 2, [[1, 0, 0, 0]] * 2, "increasing"),
        ([0.0, 0.1], [[0, 0, np.nan]] * 2, [[1, 0, 0, 0]] * 2, "NaN"),
        ([0.0, 0.1], [[0, 0, 0]] * 2, [[0, 0, 0, 0]] * 2, "zero quaternion"),
    ],
)
def test_bad_trajectories_are_refused(right_hand, times, positions, quats, match):
    with pytest.raises(core.TrajectoryError, match=match):
        core.simulate(right_hand, times, positions, quats)


def test_left_hand_mirrors_right_dynamically(right_hand, left_hand):
    t, p, q = arm_path(30, 1.0, pitch_and_stop, lambda t: np.full_like(t, 0.6))
    tl, pl, ql = arm_path(30, 1.0, pitch_and_stop, lambda t: np.full_like(t, -0.6))
    a = core.simulate(right_hand, t, p, q)
    b = core.simulate(left_hand, tl, pl, ql)
    assert np.degrees(np.max(np.abs(a - b))) < 1.0


def test_hands_simulated_together_equal_each_simulated_alone(right_hand, left_hand):
    from relaxed_hand_addon.core.pipeline import Track, simulate_track_steps
    from relaxed_hand_addon.core.rotations import quat_to_matrix
    from relaxed_hand_addon.core.steps import run_to_end, together

    t, pos, quat = arm_path(24, 3.0, pitch_and_stop, lambda t: 0.4 + 0 * t)
    R = quat_to_matrix(quat)
    track = Track(np.arange(len(t)), t, pos, R)
    runs = lambda: [simulate_track_steps(h, track, fps=24.0) for h in (right_hand, left_hand)]  # noqa: E731
    alone = [run_to_end(g) for g in runs()]
    steps = together(runs(), workers=2)
    fractions = []
    while True:
        try:
            fractions.append(next(steps))
        except StopIteration as done:
            both = done.value
            break
    assert all(np.array_equal(a, b) for a, b in zip(alone, both))  # bit for bit, in order
    assert fractions == sorted(fractions) and all(0.0 <= f <= 1.0 for f in fractions)


def test_together_stops_every_run_and_raises_the_first_error():
    import threading
    import time

    from relaxed_hand_addon.core.steps import run_to_end, together

    closed = []

    def endless(name):
        try:
            while True:
                yield 0.5
        finally:
            closed.append(name)

    def failing():
        for _ in range(5):
            time.sleep(0.01)
            yield 0.1
        raise ValueError("the hand's model is broken")

    with pytest.raises(ValueError, match="broken"):
        run_to_end(together([endless("a"), failing()], workers=2))
    assert closed == ["a"]  # the other run was stopped, its clean-up ran
    steps = together([endless("b"), endless("c")], workers=2)
    assert 0.0 <= next(steps) <= 0.5
    steps.close()  # the caller stops: both runs stop between two of their steps
    assert sorted(closed[1:]) == ["b", "c"]
    assert not [th for th in threading.enumerate() if th.name.startswith("relaxed_hand_worker")]
    # One worker: one run after the other in the caller's thread, as ``yield from`` would.
    assert run_to_end(together([iter_result(1), iter_result(2)], workers=1)) == [1, 2]


def iter_result(value):
    yield 0.5
    return value


def test_a_run_split_after_violent_frames_equals_one_run(physio_right):
    """Violent frames are redone at finer steps on the base drive's own MuJoCo model and data
    (each run sets its step and its limits' time constant): a run continued in the same
    simulation after them equals one continued from the saved state in a fresh simulation, as
    the live preview's runs, split otherwise than a bake's, must; no joint ends a frame more than
    0.5 degree past its range."""
    from relaxed_hand_addon.core.physics.stepping import HandSimulator

    t = np.arange(0.0, 1.5, 1.0 / 24.0)
    # Thumb up, then a 40 rad/s turn about the forearm's axis stopped dead: fingers flung at their limits.
    R = core.forearm_rotation(np.full_like(t, 0.2), np.clip((t - 0.4) * 40.0, 0.0, 6.0))
    P = 0.26 * R[:, :, 0]
    points = [(t[k], P[k], R[k]) for k in range(1, len(t))]
    one = HandSimulator(physio_right)
    states = one.advance_points(one.start(t[0], P[0], R[0]), points)
    assert max(one._drives) > 1  # some frames were redone at a finer step
    assert one._drives[max(one._drives)].sim is one._drives[1].sim
    lo, hi = np.asarray(physio_right.ranges).T
    Q = np.array([s.q for s in states])
    assert np.degrees(np.max(np.maximum(lo - Q, Q - hi))) < 0.5
    k = int(np.searchsorted(t, 0.7))  # after the violent frames: the rest is calm
    fresh = HandSimulator(physio_right)
    rest = np.array([s.q for s in fresh.advance_points(states[k - 1], points[k:])])
    assert np.degrees(np.max(np.abs(rest - Q[k:]))) < 1e-6
    # The last runs were at the base step: the shared model is back at its step and limits.
    model, compiled = one._drives[1].sim.model, physio_right.compiled("free")
    assert model.opt.timestep == pytest.approx(compiled.opt.timestep, rel=0.1)
    assert np.array_equal(model.jnt_solref, compiled.jnt_solref)
