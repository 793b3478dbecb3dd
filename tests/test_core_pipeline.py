"""The frame pipeline's planning: one set of rules, whatever window of frames it is asked about."""

import numpy as np
import pytest

from relaxed_hand_addon import core
from relaxed_hand_addon.core.errors import TrajectoryError
from relaxed_hand_addon.core.pipeline import FramePlan, Track, kinematic_angles, plan_frames, simulate_plan
from relaxed_hand_addon.core.pipeline.planning import subframes_per_frame
from relaxed_hand_addon.core.physics.stepping import HandSimulator

FPS = 24.0


def shot(n=60, cut_at=None, flick=(20, 24)):
    """A forearm raised slowly, flicked hard over a few frames, and (optionally) cut."""
    frames = np.arange(1, n + 1)
    inc = np.radians(-60.0 + 0.5 * (frames - 1))
    rot = np.zeros(n)
    a, b = flick
    rot[a:b] = np.radians(np.linspace(0.0, 60.0, b - a))
    rot[b:] = np.radians(60.0)
    if cut_at is not None:
        rot[cut_at - 1:] += np.radians(120.0)
    R = core.forearm_rotation(inc, rot)
    P = 0.25 * R[:, :, 0]
    return Track(frames, (frames - 1) / FPS, P, R)


def test_a_cut_restarts_the_run_and_fast_frames_want_subframes():
    track = shot(cut_at=40)
    plan = plan_frames(track.frames, track.positions, track.rotations, fps=FPS)
    assert plan.cuts == {40}
    assert all(plan.run_start[f] == 1 for f in range(1, 40)) and all(plan.run_start[f] == 40 for f in range(40, 61))
    assert plan.subframes and all(f not in plan.subframes for f in (1, 2, 40, 41))
    n = subframes_per_frame(FPS)
    assert all(subs == [f - 1 + j / n for j in range(1, n)] for f, subs in plan.subframes.items())
    assert set(plan.subframes) <= set(range(20, 27))  # only where the flick starts and stops
    # No cuts asked: the same sub-frames, one run.
    calm = plan_frames(track.frames, track.positions, track.rotations, fps=FPS, cuts=False)
    assert calm.cuts == frozenset() and set(calm.run_start.values()) == {1}


@pytest.mark.parametrize("split", [2, 5, 21, 39, 40, 41, 59])
def test_any_window_plans_as_the_whole_track_does(split):
    """The live mode plans the frames it simulates a few at a time; the bake the whole shot at
    once: given the poses before a window (and the one after), the window's plan is the whole
    track's for those frames."""
    track = shot(cut_at=40)
    whole = plan_frames(track.frames, track.positions, track.rotations, fps=FPS)
    k = split - 1  # the window starts at frame ``split``
    asked = []

    def after():
        asked.append(True)
        return track.pose(k + 8) if k + 8 < len(track) else None

    window = plan_frames(track.frames[k:k + 8], track.positions[k:k + 8], track.rotations[k:k + 8], fps=FPS,
                         run_start=whole.run_start[split - 1] if split > 1 else None,
                         before=[track.pose(j) for j in (k - 2, k - 1) if j >= 0], after=after)
    frames = window.frames
    assert {f: whole.run_start[f] for f in frames} == window.run_start
    assert window.cuts == {f for f in whole.cuts if f in frames}
    assert window.subframes == {f: s for f, s in whole.subframes.items() if f in frames}
    # The frame after is read only where a cut at the window's last frame must see it.
    assert len(asked) <= 1


def test_the_plan_places_readings_in_their_steps():
    plan = FramePlan((3, 4, 5), {3: 1, 4: 1, 5: 1}, frozenset(), {4: [3.25, 3.5], 5: [4.5]})
    assert plan.wanted() == [3.25, 3.5, 4.5]
    readings = [(np.full(3, i), np.eye(3)) for i in range(3)]
    between = plan.between(readings, lambda f: f / 2.0)
    assert [t for t, _, _ in between[4]] == [1.625, 1.75] and between[5][0][0] == 2.25
    assert between[5][0][1][0] == 2.0


def test_a_track_refuses_gaps_and_mismatched_shapes():
    with pytest.raises(TrajectoryError, match="consecutive"):
        Track(np.array([1, 2, 4]), np.zeros(3), np.zeros((3, 3)), np.tile(np.eye(3), (3, 1, 1)))
    with pytest.raises(TrajectoryError, match="one time"):
        Track(np.array([1, 2]), np.zeros(3), np.zeros((2, 3)), np.tile(np.eye(3), (2, 1, 1)))


def test_a_window_continued_from_its_state_is_the_whole_run(physio_right, physio_model):
    """Simulated in windows, each from the state the one before ended with, the frames are those
    of one run through the whole shot (what the live mode's runs and the bake must agree on)."""
    track = shot(n=48, cut_at=30)
    whole_plan = plan_frames(track.frames, track.positions, track.rotations, fps=FPS)
    whole = simulate_plan(HandSimulator(physio_right, physio_model.lookup), whole_plan, track)
    sim = HandSimulator(physio_right, physio_model.lookup)
    states = simulate_plan(sim, plan_frames(track.frames[:10], track.positions[:10], track.rotations[:10], fps=FPS,
                                            after=track.pose(10)), Track(*(a[:10] for a in (
                                                track.frames, track.times, track.positions, track.rotations))))
    for k in range(10, 48, 9):
        j = min(k + 9, 48)
        part = Track(track.frames[k:j], track.times[k:j], track.positions[k:j], track.rotations[k:j])
        plan = plan_frames(part.frames, part.positions, part.rotations, fps=FPS,
                           run_start=whole_plan.run_start[int(track.frames[k - 1])],
                           before=[track.pose(i) for i in (k - 2, k - 1)],
                           after=track.pose(j) if j < 48 else None)
        states += simulate_plan(sim, plan, part, state=states[-1])
    Q_whole, Q_parts = np.array([s.q for s in whole]), np.array([s.q for s in states])
    assert np.degrees(np.max(np.abs(Q_whole - Q_parts))) < 1e-6
    assert states[29].restarted and not states[28].restarted  # frame 30 is the cut: a restart


def test_kinematic_angles_are_the_lookup(physio_model):
    track = shot(n=30)
    inc, rot = core.orientation(track.rotations)
    assert np.array_equal(kinematic_angles(physio_model, track.rotations), physio_model.lookup_many(inc, rot))
