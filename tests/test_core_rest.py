"""The kinematic mode's rest on colliders (core, no Blender): a hand lowered onto a table, onto
the edge of an armrest and onto a knee, and a hanging hand brought against a thigh, in the
kinematic and the dynamic mode alike; the rest exactly the lookup where nothing is in reach."""

import math

import numpy as np
import pytest

from relaxed_hand_addon.core import pipeline
from relaxed_hand_addon.core.contact import Collider, ColliderTrack
from relaxed_hand_addon.core.contact.colliders import signed_distance
from relaxed_hand_addon.core.contact.measure import bone_axis_points, bone_turns, deepest, self_penetration
from relaxed_hand_addon.core.contact.rest import ContactRest, hand_reach, in_reach
from relaxed_hand_addon.core.forearm import forearm_rotation
from relaxed_hand_addon.core.steps import run_to_end

FPS = 24.0
TOP = 1.0
SPEED = 0.03  # m/s: a hand set down at a natural, unhurried speed


def _path(start, end, hold=24):
    """Wrist positions from ``start`` to ``end`` at SPEED, then held, with a still lead-in."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    n = max(2, int(round(np.linalg.norm(end - start) / SPEED * FPS)))
    s = np.linspace(0.0, 1.0, n)[:, None]
    return np.concatenate([np.repeat(start[None], 6, 0), start + s * (end - start), np.repeat(end[None], hold, 0)])


def _track(wrists, forearm, collider, position, rotation=np.eye(3)):
    n = len(wrists)
    tracks = (ColliderTrack(collider, np.repeat(np.asarray(position, float)[None], n, 0), np.repeat(rotation[None], n, 0)),)
    return pipeline.Track(np.arange(n), np.arange(n) / FPS, wrists, np.repeat(forearm[None], n, 0), colliders=tracks)


def _hanging_beside_thigh(hand, km):
    """A hanging hand brought sideways against a thigh (a vertical capsule) on its palm's side,
    where its curled fingers reach: the wrist stops 3.5 cm from the thigh's skin, the relaxed
    fingers would go 1.5 cm and more into it."""
    forearm = forearm_rotation(-math.pi / 2, 0.0)
    q = pipeline.kinematic_angles(km, forearm[None])
    points = bone_axis_points(hand, q, np.zeros((1, 3)), forearm[None])[0]
    palm_side = -forearm[:, 2]  # the dorsal axis, reversed: horizontal for a hanging forearm
    radius = 0.07
    centre = palm_side * (0.035 + radius) + np.array([0.0, 0.0, TOP + points[:, 2].mean()])
    # The thigh still; the wrist brought from 12 cm farther away.
    wrists = _path(np.array([0, 0, TOP]) - 0.12 * palm_side, np.array([0, 0, TOP]))
    return _track(wrists, forearm, Collider("thigh", "capsule", (radius, 0.25)), centre)


def scenarios(hand, km):
    palm_down = forearm_rotation(0.0, 0.0)
    lowered = _path([0, 0, TOP + 0.15], [0, 0, TOP + 0.03])
    return {
        "table": _track(lowered, palm_down, Collider("table", "box", (0.5, 0.5, 0.02)), [0.2, 0, TOP - 0.02]),
        # An armrest ending 5 cm past the wrist: the palm's heel on it, the hand over its edge.
        "armrest": _track(lowered, palm_down, Collider("armrest", "box", (0.25, 0.08, 0.02)), [-0.20, 0, TOP - 0.02]),
        "knee": _track(lowered, palm_down, Collider("knee", "sphere", (0.06,)), [0.07, 0, TOP - 0.06]),
        "thigh": _hanging_beside_thigh(hand, km),
    }


def _free(track):
    return pipeline.Track(track.frames, track.times, track.positions, track.rotations)


def _solve(mode, hand, km, track):
    if mode == "kinematic":
        return pipeline.kinematic_track_angles(km, track)
    return run_to_end(pipeline.simulate_track_steps(hand, track, fps=FPS, guess=km.lookup))


def _distances(track, points):
    c = track.colliders[0]
    return np.array([signed_distance(c.collider, c.positions[k], c.rotations[k], points[k]).min()
                     for k in range(len(points))])


@pytest.mark.parametrize("mode", ["kinematic", "dynamic"])
@pytest.mark.parametrize("scene", ["table", "armrest", "knee", "thigh"])
def test_the_hand_rests_on_what_it_is_brought_to(physio_right, physio_model, mode, scene):
    hand, km = physio_right, physio_model
    track = scenarios(hand, km)[scene]
    free = pipeline.kinematic_angles(km, track.rotations)
    free_points = bone_axis_points(hand, free, track.positions, track.rotations)
    assert deepest(track.colliders[0], free_points)[-1] > 0.015  # without contact, the hand goes in
    q = _solve(mode, hand, km, track)
    assert np.all(np.isfinite(q))
    points = bone_axis_points(hand, q, track.positions, track.rotations)
    assert deepest(track.colliders[0], points).max() == 0.0  # no bone axis inside, any frame
    assert 0.0 < _distances(track, points)[-1] < 0.03  # resting on it, not propped up
    lo, hi = np.array(hand.ranges).T
    assert np.degrees(np.max(np.maximum(lo - q, q - hi))) <= 0.5
    assert bone_turns(hand, q, track.rotations).max() <= 5.0  # no jump as it comes to rest
    assert self_penetration(hand, q).max() <= 0.001  # nor a fingertip pressed into another finger


def test_frames_out_of_reach_are_the_lookup_exactly(physio_right, physio_model):
    hand, km = physio_right, physio_model
    table = scenarios(hand, km)["table"].colliders[0]
    track = _track(_path([0, 0, TOP + 0.4], [0, 0, TOP + 0.03]), forearm_rotation(0.0, 0.0), table.collider,
                   table.positions[0])
    rests = in_reach(hand, track.positions, track.colliders)
    assert not rests.all() and rests.any()
    q = pipeline.kinematic_track_angles(km, track)
    free = pipeline.kinematic_angles(km, track.rotations)
    assert np.array_equal(q[~rests], free[~rests])
    # Far above the table, nothing is in reach: the lookup itself.
    far = _track(track.positions + [0, 0, hand_reach(hand) + 0.1], track.rotations[0], track.colliders[0].collider,
                 track.colliders[0].positions[0])
    assert not in_reach(hand, far.positions, far.colliders).any()
    assert np.array_equal(pipeline.kinematic_track_angles(km, far), pipeline.kinematic_angles(km, far.rotations))


def test_the_rest_is_an_equilibrium_that_lets_go(physio_right, physio_model):
    """Held still, the rest stays where it is (a static equilibrium, not a motion); lifted off, the
    hand is its relaxed pose again and the stretch ends on it."""
    hand, km = physio_right, physio_model
    table = scenarios(hand, km)["table"].colliders[0]
    down = np.array([0, 0, TOP + 0.03])
    lowered = _path([0, 0, TOP + 0.15], down, hold=48)  # held two seconds
    lifted = np.concatenate([lowered, _path(down, down + [0, 0, 0.35], hold=24)[6:]])
    n = len(lifted)
    lift = _track(lifted, forearm_rotation(0.0, 0.0), table.collider, table.positions[0])
    q = pipeline.kinematic_track_angles(km, lift)
    held = slice(len(lowered) - 12, len(lowered))
    # Still, but for a joint held at its range's end by the table (a tenth of a degree either way).
    assert np.degrees(np.abs(np.diff(q[held], axis=0))).max() < 0.25
    free = pipeline.kinematic_angles(km, lift.rotations)
    assert not in_reach(hand, lift.positions, lift.colliders)[-1]
    assert np.array_equal(q[-1], free[-1])  # let go: the relaxed pose itself
    points = bone_axis_points(hand, q, lift.positions, lift.rotations)
    assert _distances(lift, points)[-1] > 0.05 and deepest(lift.colliders[0], points).max() == 0.0
    assert n == len(q)


def test_a_tensed_hand_rests_too(physio_right, physio_model):
    """Under tension the kinematic pose is the held key's; on a table it is rested from there."""
    hand, km = physio_right, physio_model
    track = scenarios(hand, km)["table"]
    n = len(track)
    keys = np.repeat(np.asarray(hand.set_points, float)[None], n, 0)
    tensed = pipeline.Track(track.frames, track.times, track.positions, track.rotations, np.full((n, 23), 0.5), keys,
                            track.colliders)
    q = pipeline.kinematic_track_angles(km, tensed)
    target = pipeline.kinematic_angles(km, tensed.rotations, tensed.tension, tensed.keys)
    rests = in_reach(hand, track.positions, track.colliders)
    assert np.array_equal(q[~rests], target[~rests])
    # In reach but clear of the table, the rest holds the tensed pose itself.
    clear = rests & (np.arange(n) < 12)
    assert clear.any() and np.degrees(np.abs(q[clear] - target[clear])).max() < 0.01
    points = bone_axis_points(hand, q, track.positions, track.rotations)
    assert deepest(track.colliders[0], points).max() == 0.0


def test_a_rest_needs_a_collider(physio_right):
    with pytest.raises(ValueError, match="at least one collider"):
        ContactRest(physio_right, [])


def test_windows_continued_from_the_frame_before_are_the_whole_rest(physio_right, physio_model):
    """The live preview solves a frame (or a few) at a time from the one before: the same rest."""
    from relaxed_hand_addon.core.contact.rest import collider_rows, rest_track

    hand, km = physio_right, physio_model
    knee = scenarios(hand, km)["knee"].colliders[0]
    down = np.array([0, 0, TOP + 0.03])
    wrists = np.concatenate([_path([0, 0, TOP + 0.35], down, hold=12), _path(down, [0, 0, TOP + 0.35], hold=6)[6:]])
    track = _track(wrists, forearm_rotation(0.0, 0.0), knee.collider, knee.positions[0])
    targets = pipeline.kinematic_angles(km, track.rotations)
    act = np.zeros((len(track), 46))
    rest = ContactRest(hand, [track.colliders[0].collider])
    whole = rest_track(rest, track.times, track.positions, track.rotations, targets, act, track.colliders)
    assert whole.rested.any() and not whole.rested.all()
    pieces, before = [], None
    n = len(track)
    for a, b in ((0, 60), (60, 61), (61, 200), (200, 210), (210, 290), (290, n)):
        sub = tuple(ColliderTrack(c.collider, c.positions[a:b], c.rotations[a:b]) for c in track.colliders)
        part = rest_track(rest, track.times[a:b], track.positions[a:b], track.rotations[a:b], targets[a:b], act[a:b],
                          sub, before=before)
        pieces.append(part.angles)
        before = part.frames[-1]
    assert np.degrees(np.abs(np.concatenate(pieces) - whole.angles)).max() < 1e-3
    assert collider_rows(track.colliders).shape == (len(track), 1, 7)


@pytest.fixture(scope="module")
def left_model(physio_left):
    from relaxed_hand_addon import core

    return core.sample(physio_left)


@pytest.mark.parametrize("mode", ["kinematic", "dynamic"])
def test_a_left_hand_rests_on_a_hull_and_on_a_floor(physio_left, left_model, mode):
    """The other hand, a mesh's convex hull (a table given as its vertices) and an endless plane."""
    hand, km = physio_left, left_model
    table = scenarios(hand, km)["table"]
    cube = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.02, 0.02)])
    lo, hi = np.array(hand.ranges).T
    for collider, position in ((Collider("hull", "hull", points=cube), [0.2, 0, TOP - 0.02]),
                               (Collider("floor", "plane"), [0.0, 0.0, TOP])):
        track = _track(table.positions, table.rotations[0], collider, position)
        q = _solve(mode, hand, km, track)
        points = bone_axis_points(hand, q, track.positions, track.rotations)
        assert np.all(np.isfinite(q)) and deepest(track.colliders[0], points).max() == 0.0
        assert 0.0 < _distances(track, points)[-1] < 0.03
        assert np.degrees(np.max(np.maximum(lo - q, q - hi))) <= 0.5
