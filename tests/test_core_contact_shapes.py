"""The hand's collision shapes from its skin (core): fitted to skin points, compiled as weightless
geoms that collide in the model's stead, and the hand rests on them."""

import math

import mujoco
import numpy as np
import pytest

from relaxed_hand_addon.core import pipeline
from relaxed_hand_addon.core.contact import Collider, ColliderTrack
from relaxed_hand_addon.core.contact.measure import bone_axis_points
from relaxed_hand_addon.core.contact.shapes import ContactShapes, capsule_radius, palm_half
from relaxed_hand_addon.core.errors import GeometryError
from relaxed_hand_addon.core.forearm import forearm_rotation
from relaxed_hand_addon.core.hand import mjcf

TABLE = Collider("table", "box", (0.5, 0.5, 0.02))


def test_a_capsule_holds_the_skin_around_its_bone():
    rng = np.random.default_rng(0)
    t = rng.uniform(0.0, 1.0, 400)
    angle = rng.uniform(0.0, 2 * math.pi, 400)
    r = np.where(rng.uniform(size=400) < 0.95, 0.01, 0.03)  # a few stray points farther out
    points = np.stack([0.04 * t, r * np.cos(angle), r * np.sin(angle)], axis=1)
    assert capsule_radius([0, 0, 0], [0.04, 0, 0], points) == pytest.approx(0.01, abs=1e-9)
    assert capsule_radius([0, 0, 0], [0.04, 0, 0], points[:3]) is None  # too few: the model's
    local = np.stack([rng.uniform(0, 0.1, 400), rng.uniform(-0.04, 0.04, 400), rng.uniform(-0.01, 0.01, 400)], axis=1)
    half = palm_half(local, [0.05, 0.0, 0.0])
    assert half[0] == pytest.approx(0.036, abs=0.002) and half[1] == pytest.approx(0.009, abs=0.001)


def test_shapes_refuse_what_is_not_a_size():
    with pytest.raises(GeometryError, match="positive"):
        ContactShapes((("index_distal", -0.01),))
    with pytest.raises(GeometryError, match="palm"):
        ContactShapes(palm_half=(0.04,))
    assert ContactShapes((("b", 0.01), ("a", 0.02))).radii == (("a", 0.02), ("b", 0.01))


def test_the_skin_collides_and_the_model_weighs(physio_right):
    hand = physio_right
    capsules = {b.name: b.geom[2] for b in mjcf.body_layout(hand.geometry) if b.geom and b.geom[0] == "capsule"}
    skin = ContactShapes(tuple((n, r + 0.004) for n, r in capsules.items()), palm_half=(0.05, 0.02))
    plain = mjcf.compile_model(hand.mjcf("free", colliders=(TABLE,)))
    sized = mjcf.compile_model(hand.mjcf("free", colliders=(TABLE,), skin=skin))
    assert np.allclose(plain.body_mass, sized.body_mass) and np.allclose(plain.body_inertia, sized.body_inertia)
    for name, r in capsules.items():
        assert sized.geom(name).contype[0] == 0 and sized.geom(f"{name}_skin").contype[0] == 1
        assert sized.geom(f"{name}_skin").size[0] == pytest.approx(r + 0.004)
    assert sized.geom("palm_skin").size[1:] == pytest.approx([0.05, 0.02])
    assert mujoco.mj_name2id(plain, mujoco.mjtObj.mjOBJ_GEOM, "palm_skin") == -1


@pytest.mark.parametrize("mode", ["kinematic", "dynamic"])
def test_a_thicker_skin_rests_higher(physio_right, physio_model, mode):
    from relaxed_hand_addon.core.steps import run_to_end

    hand, km = physio_right, physio_model
    n = 72
    wrists = np.stack([np.zeros(n), np.zeros(n), 1.0 + np.concatenate([np.linspace(0.15, 0.03, 48), np.full(24, 0.03)])], 1)
    forearms = np.repeat(forearm_rotation(0.0, 0.0)[None], n, 0)
    table = (ColliderTrack(TABLE, np.repeat([[0.2, 0.0, 0.98]], n, 0), np.repeat(np.eye(3)[None], n, 0)),)
    capsules = {b.name: b.geom[2] for b in mjcf.body_layout(hand.geometry) if b.geom and b.geom[0] == "capsule"}
    lowest = []
    for extra in (0.0, 0.004):
        skin = ContactShapes(tuple((name, r + extra) for name, r in capsules.items())) if extra else None
        track = pipeline.Track(np.arange(n), np.arange(n) / 24.0, wrists, forearms, colliders=table, skin=skin)
        q = (pipeline.kinematic_track_angles(km, track) if mode == "kinematic" else
             run_to_end(pipeline.simulate_track_steps(hand, track, fps=24.0, guess=km.lookup)))
        lowest.append(bone_axis_points(hand, q[-1:], wrists[-1:], forearms[-1:])[0, :, 2].min() - 1.0)
    assert lowest[1] - lowest[0] == pytest.approx(0.004, abs=0.0015)
