"""Shared fixtures: the default tuned hands and their kinematic models, built once per session."""

import os
import tempfile

import pytest

# bpy writes user files under ~/.config/blender unless pointed elsewhere; keep
# them in a temp dir even when pytest is run without the Makefile.
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="relaxed_hand_user_"))


@pytest.fixture(scope="session")
def right_hand():
    from relaxed_hand_addon import core

    return core.tune(core.default_hand("right"))


@pytest.fixture(scope="session")
def left_hand():
    from relaxed_hand_addon import core

    return core.tune(core.default_hand("left"))


@pytest.fixture(scope="session")
def right_model(right_hand):
    from relaxed_hand_addon import core

    return core.sample(right_hand)
