"""Solving a planned window: the lookup's angles (kinematic) or the simulation's states
(dynamic), continuing from a given state or starting from rest."""

from __future__ import annotations

from typing import Generator, Optional, Sequence

import numpy as np

from ..forearm import orientation
from ..hand.paper_data import GRAVITY_M_S2
from ..physics.dynamics import validate_trajectory
from ..physics.stepping import HandSimulator, SimState
from ..rotations import quat_to_matrix
from ..steps import run_to_end
from .planning import FramePlan, plan_frames
from .track import Track

# A long simulation tells its progress (and may be stopped) every this many frames.
PROGRESS_EVERY = 10


def kinematic_angles(model, rotations: np.ndarray, tension: Optional[np.ndarray] = None,
                     keys: Optional[np.ndarray] = None, start: Optional[np.ndarray] = None) -> np.ndarray:
    """(N, 23) relaxed DOF angles of a :class:`~..lookup.kinematic_model.KinematicModel` at the
    forearm ``rotations`` (N, 3, 3), world.  With ``tension`` (N, 23) per-DOF tensions about the
    keyed poses ``keys`` (N, 23): the static equilibria of the hand's blended muscles there
    (:func:`..physics.muscles.tensed_poses`, solved from ``start`` (N, 23) where given, e.g. a
    frame's pose a moment before, else from the lookup); frames without tension are the
    lookup's, exactly."""
    from ..forearm import gravity_vectors
    from ..physics.muscles import tensed_poses

    inc, rot = orientation(np.asarray(rotations, dtype=float))
    relaxed = model.lookup_many(inc, rot)
    if tension is None or not np.any(np.asarray(tension) > 0.0):
        return relaxed
    G = gravity_vectors(np.atleast_1d(inc), np.atleast_1d(rot)) * GRAVITY_M_S2
    return tensed_poses(model.hand, G, tension, keys, relaxed, start=start)


def kinematic_track_angles(model, track: Track, rest=None) -> np.ndarray:
    """(N, 23) the kinematic mode's DOF angles of a whole ``track``: :func:`kinematic_angles` of
    its forearm (and its tension), rested on its colliders where it has any
    (:func:`..contact.rest.rest_track`, with ``rest`` a :class:`..contact.rest.ContactRest` of the
    hand and the track's colliders, made here when not given).  Frames with no collider within
    reach are the lookup's exactly."""
    targets = kinematic_angles(model, track.rotations, track.tension, track.keys)
    if not track.colliders:
        return targets
    from ..contact.rest import ContactRest, rest_track
    from ..physics.muscles import activation

    if rest is None:
        rest = ContactRest(model.hand, [c.collider for c in track.colliders], skin=track.skin)
    if track.tension is not None:
        relaxed = model.lookup_many(*orientation(np.asarray(track.rotations, dtype=float)))
        act = activation(model.hand, track.tension, track.keys, relaxed)
    else:
        act = np.zeros((len(track), 2 * targets.shape[1]))
    return rest_track(rest, track.times, track.positions, track.rotations, targets, act, track.colliders).angles


def simulate_plan_steps(sim: HandSimulator, plan: FramePlan, track: Track, between: Optional[dict] = None, *,
                        state: Optional[SimState] = None, preroll: float = 0.0
                        ) -> Generator[float, None, list]:
    """Simulate the window ``plan`` was made for (``track``: its frames' times and poses) with
    ``sim``: from ``state`` (the state at the frame before the window), or with None from the
    static equilibrium of the first frame (after ``preroll`` seconds holding it), through the
    sub-frame readings ``between`` ({frame: [(time, position, rotation)]}), restarting from rest
    at the plan's cuts.  The frames between two cuts run in one MuJoCo call.  Yields the
    fraction of the window done every PROGRESS_EVERY frames; returns the states (N)."""
    between = between or {}
    if track.tension is not None and not sim.muscles:
        raise ValueError("A track with tension needs a HandSimulator with muscles.")
    if len(track.colliders) != len(sim.colliders):
        raise ValueError("A track's colliders must be its HandSimulator's.")
    frames = list(plan.frames)
    n = len(frames)
    out: list = []
    k = 0
    if state is None:
        if preroll > 0:
            state = sim.start(track.times[0] - preroll, *track.pose(0), tension=track.tensed(0),
                              colliders=track.colliders_at(0))
            state = sim.advance_points(state, [(track.times[0], *track.pose(0), track.tensed(0),
                                                track.colliders_at(0))])[-1]
        else:
            state = sim.start(track.times[0], *track.pose(0), tension=track.tensed(0), colliders=track.colliders_at(0))
        out.append(state)
        k = 1
    cut_index = sorted(frames.index(f) for f in plan.cuts)
    while k < n:
        if frames[k] in plan.cuts:
            state = sim.start(track.times[k], *track.pose(k), tension=track.tensed(k), colliders=track.colliders_at(k))
            out.append(state)
            k += 1
            continue
        stop = next((c for c in cut_index if c > k), n)
        points, ends = [], []
        for j in range(k, stop):
            points += between.get(frames[j], ())
            points.append((track.times[j], *track.pose(j), track.tensed(j), track.colliders_at(j)))
            ends.append(len(points) - 1)
        run = sim.advance_points_steps(state, points)
        frame_of = {e: k + i for i, e in enumerate(ends)}
        while True:
            try:
                done = next(run)
            except StopIteration as finished:
                states = finished.value
                break
            j = frame_of.get(done - 1)
            if j is not None and j % PROGRESS_EVERY == 0:
                yield j / n
        out += [states[e] for e in ends]
        state = out[-1]
        k = stop
    return out


def simulate_plan(sim: HandSimulator, plan: FramePlan, track: Track, between: Optional[dict] = None, *,
                  state: Optional[SimState] = None, preroll: float = 0.0) -> list:
    """:func:`simulate_plan_steps` run to its end: the states (N)."""
    return run_to_end(simulate_plan_steps(sim, plan, track, between, state=state, preroll=preroll))


def simulate_track_steps(hand, track: Track, between: Optional[dict] = None, *, fps: float, preroll: float = 0.0,
                         plan: Optional[FramePlan] = None, guess=None) -> Generator[float, None, np.ndarray]:
    """A whole track from rest at its first frame: DOF angles (N, 23), as the live preview
    gives them played from that frame.  ``plan``: the track's :func:`plan_frames` (made here
    when not given; its sub-frames then go unread); ``guess`` as :class:`HandSimulator`'s."""
    if plan is None:
        plan = plan_frames(track.frames, track.positions, track.rotations, fps=fps)
    sim = HandSimulator(hand, guess, muscles=track.tension is not None, colliders=[c.collider for c in track.colliders],
                        skin=track.skin)
    states = yield from simulate_plan_steps(sim, plan, track, between, preroll=preroll)
    return np.array([s.q for s in states]).reshape(len(track), len(hand.ranges))


def simulate(model, times: Sequence[float], forearm_positions: np.ndarray, forearm_quaternions: np.ndarray,
             preroll: float = 0.0) -> np.ndarray:
    """Dynamic relaxed hand: DOF angles (len(times), 23) in radians.

    ``times`` (T,) seconds, strictly increasing; ``forearm_positions`` (T, 3) metres, the wrist
    joint centre; ``forearm_quaternions`` (T, 4) (w, x, y, z) of the forearm frame whose columns
    are its distal, lateral = dorsal x distal and dorsal axes in world space, Z up.  Starts from
    the static equilibrium of the first pose, after ``preroll`` seconds holding it; sample to
    sample as the bakes and the live preview simulate (no cuts: the samples are what they are).
    """
    t, p, qt = validate_trajectory(times, forearm_positions, forearm_quaternions)
    n = len(t)
    track = Track(np.arange(n), t, p, quat_to_matrix(qt))
    plan = FramePlan(tuple(range(n)), {k: 0 for k in range(n)})
    states = simulate_plan(HandSimulator(model), plan, track, preroll=max(float(preroll), 0.0))
    return np.array([s.q for s in states])


__all__ = ["PROGRESS_EVERY", "kinematic_angles", "kinematic_track_angles", "simulate", "simulate_plan", "simulate_plan_steps",
           "simulate_track_steps"]
