"""Contact in the simulated hand (core, no Blender): colliders as moving bodies, the hand set
down on them, resting, slammed and lifted."""

import math

import numpy as np
import pytest

from relaxed_hand_addon.core import pipeline
from relaxed_hand_addon.core.contact import Collider, ColliderTrack
from relaxed_hand_addon.core.contact.measure import bone_axis_points, deepest
from relaxed_hand_addon.core.forearm import forearm_rotation
from relaxed_hand_addon.core.steps import run_to_end

FPS = 24.0
TOP = 1.0  # the table top's height, m
TABLE = Collider("table", "box", (0.5, 0.5, 0.02))


def table_track(n):
    return ColliderTrack(TABLE, np.repeat(np.array([[0.2, 0.0, TOP - 0.02]]), n, 0), np.repeat(np.eye(3)[None], n, 0))


def shot(heights, inclination=0.0, rotation=0.0):
    """A palm-down forearm whose wrist is at ``heights`` (N,) over the table top, and its track."""
    n = len(heights)
    wrists = np.stack([np.zeros(n), np.zeros(n), TOP + np.asarray(heights)], axis=1)
    forearms = np.repeat(forearm_rotation(inclination, rotation)[None], n, 0)
    return pipeline.Track(np.arange(n), np.arange(n) / FPS, wrists, forearms, colliders=(table_track(n),))


def simulate(hand, km, track):
    return run_to_end(pipeline.simulate_track_steps(hand, track, fps=FPS, guess=km.lookup))


def test_a_hand_lowered_onto_a_table_rests_on_it(physio_right, physio_model):
    hand, km = physio_right, physio_model
    heights = np.concatenate([np.linspace(0.15, 0.03, 24), np.full(24, 0.03)])
    track = shot(heights)
    q = simulate(hand, km, track)
    points = bone_axis_points(hand, q, track.positions, track.rotations)
    assert deepest(track.colliders[0], points).max() == 0.0  # no bone axis below the top, any frame
    lowest = points[..., 2].min(axis=1) - TOP
    assert 0.0 < lowest[-1] < 0.03  # resting on it, not propped up
    free = simulate(hand, km, pipeline.Track(track.frames, track.times, track.positions, track.rotations))
    assert (bone_axis_points(hand, free[-1:], track.positions[-1:], track.rotations[-1:])[..., 2].min() - TOP) < -0.05


def test_an_arm_slammed_onto_the_table_and_lifted(physio_right, physio_model):
    hand, km = physio_right, physio_model
    # 20 cm above, down to 3 cm at 3 m/s (in 1.4 frames), held half a second, lifted again.
    heights = np.concatenate([np.full(6, 0.20), [0.20 - 3.0 / FPS], np.full(12, 0.03), np.linspace(0.03, 0.25, 6),
                              np.full(12, 0.25)])
    heights = np.maximum(heights, 0.03)
    track = shot(heights)
    q = simulate(hand, km, track)
    assert np.all(np.isfinite(q))
    lo, hi = np.array(hand.ranges).T
    assert np.degrees(np.max(np.maximum(lo - q, q - hi))) <= 0.5
    points = bone_axis_points(hand, q, track.positions, track.rotations)
    assert deepest(track.colliders[0], points).max() == 0.0
    lowest = points[..., 2].min(axis=1) - TOP
    assert lowest[-1] > 0.05  # lifted, the hand leaves the table


def test_colliders_out_of_reach_change_nothing(physio_right, physio_model):
    hand, km = physio_right, physio_model
    heights = np.linspace(0.6, 0.5, 20)  # far above the table
    track = shot(heights)
    a = simulate(hand, km, track)
    b = simulate(hand, km, pipeline.Track(track.frames, track.times, track.positions, track.rotations))
    assert np.degrees(np.max(np.abs(a - b))) < 1e-6


def test_an_arm_dropped_onto_the_table_in_one_frame_does_not_explode(physio_right, physio_model):
    """17 cm in one frame (4 m/s): the run that diverges at the base step is redone finer."""
    hand, km = physio_right, physio_model
    track = shot(np.concatenate([np.full(6, 0.20), np.full(13, 0.03)]))
    q = simulate(hand, km, track)
    assert np.all(np.isfinite(q))
    lo, hi = np.array(hand.ranges).T
    assert np.degrees(np.max(np.maximum(lo - q, q - hi))) <= 0.5
    assert deepest(track.colliders[0], bone_axis_points(hand, q, track.positions, track.rotations)).max() == 0.0
