"""Shared fixtures: the tuned hands (the paper's and the physiological model) and their kinematic
models, built once per session."""

import os
import tempfile

import pytest

# bpy writes user files under ~/.config/blender unless pointed elsewhere; keep
# them in a temp dir even when pytest is run without the Makefile.
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="relaxed_hand_user_"))


@pytest.fixture(scope="session")
def right_hand():
    """The paper's model (passive="paper"), as the tests before the physiological model had it."""
    from relaxed_hand_addon import core

    return core.tune(core.default_hand("right"), passive="paper")


@pytest.fixture(scope="session")
def left_hand():
    from relaxed_hand_addon import core

    return core.tune(core.default_hand("left"), passive="paper")


@pytest.fixture(scope="session")
def physio_right():
    """The default: the physiological passive model with tenodesis."""
    from relaxed_hand_addon import core

    return core.tune(core.default_hand("right"))


@pytest.fixture(scope="session")
def physio_left():
    from relaxed_hand_addon import core

    return core.tune(core.default_hand("left"))


@pytest.fixture(scope="session")
def physio_model(physio_right):
    from relaxed_hand_addon import core

    return core.sample(physio_right)


@pytest.fixture(scope="session")
def right_model(right_hand):
    from relaxed_hand_addon import core

    return core.sample(right_hand)


@pytest.fixture(scope="session")
def built_file(tmp_path_factory):
    """The sample scene with both hands built on a 10-degree grid, saved once per session
    (the tests of behaviour, not accuracy, open copies of it)."""
    import bpy

    from blender_helpers import activate, open_sample, register_addon

    register_addon()
    folder = tmp_path_factory.mktemp("built")
    obj = open_sample(folder)
    activate(obj)
    bpy.ops.relaxed_hand.detect()
    for h in obj.relaxed_hand.hands:
        h.grid_step = "10"
    assert bpy.ops.relaxed_hand.build(hand_index=-1) == {"FINISHED"}
    path = str(folder / "built.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return path
