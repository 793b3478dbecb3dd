"""Fingers and palm against each other: no fingertip inside another digit's capsules or the palm,
over the whole lookup grid (every forearm orientation it stores) and along a flicked and twisted
arm in both modes."""

import numpy as np

from relaxed_hand_addon import core
from relaxed_hand_addon.core import pipeline
from relaxed_hand_addon.core.contact.measure import self_penetration
from relaxed_hand_addon.core.steps import run_to_end

FPS = 24.0
MM = 1e-3


def test_the_measure_sees_a_fingertip_pressed_into_the_palm(physio_right):
    lo, hi = np.array(physio_right.ranges).T
    assert self_penetration(physio_right, hi[None])[0] > 1 * MM  # a fist curled past the palm's surface
    assert self_penetration(physio_right, np.asarray(physio_right.set_points, dtype=float)[None])[0] <= 1 * MM


def test_no_fingertip_is_inside_another_digit_anywhere_on_the_grid(physio_right, physio_model):
    angles = physio_model.angles.reshape(-1, physio_model.angles.shape[-1])
    assert len(angles) == np.prod(physio_model.shape[:2])
    assert self_penetration(physio_right, angles).max() <= 1 * MM


def test_nor_along_a_flicked_and_twisted_arm(physio_right, physio_model):
    n = 96
    frames = np.arange(n)
    inc = np.radians(-60.0 + 1.2 * frames)
    rot = np.zeros(n)
    rot[20:24] = np.radians(np.linspace(0.0, 60.0, 4))  # a flick
    rot[24:] = np.radians(60.0) + np.radians(np.linspace(0.0, -150.0, n - 24))  # and a slow twist back past
    R = core.forearm_rotation(inc, rot)
    track = pipeline.Track(frames, frames / FPS, 0.25 * R[:, :, 0], R)
    kinematic = pipeline.kinematic_angles(physio_model, R)
    dynamic = run_to_end(pipeline.simulate_track_steps(physio_right, track, fps=FPS, guess=physio_model.lookup))
    assert self_penetration(physio_right, kinematic).max() <= 1 * MM
    assert self_penetration(physio_right, dynamic).max() <= 1 * MM
