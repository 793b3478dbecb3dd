"""#7: the extension zip this Blender line installs, built by Blender's own tools, installed and used."""

import json
import os
import subprocess
import sys
import zipfile

import pytest

from blender_helpers import ROOT, SAMPLE

sys.path.insert(0, str(ROOT / "packaging"))
import build_extension  # noqa: E402

LINE = f"{sys.version_info.major}.{sys.version_info.minor}"
PLATFORM = "linux-x64"
HANDLERS = ("frame_change_pre", "frame_change_post", "load_post", "save_pre", "save_post")


@pytest.fixture(scope="module")
def built_zip(tmp_path_factory):
    if not sys.platform.startswith("linux"):
        pytest.skip("the install test installs the linux-x64 zip")
    out = tmp_path_factory.mktemp("dist")
    (path,) = build_extension.build([LINE], [PLATFORM], str(out), str(ROOT / "build" / "wheels"), log=lambda m: None)
    return path


def test_zip_has_one_line_of_wheels_and_no_tooling(built_zip):
    import tomllib

    with zipfile.ZipFile(built_zip) as z:
        names = z.namelist()
        manifest = tomllib.loads(z.read("blender_manifest.toml").decode())
    assert "__init__.py" in names and "core/__init__.py" in names
    wheels = [n for n in names if n.endswith(".whl")]
    tag = "cp" + LINE.replace(".", "")
    assert len(wheels) == 1 and f"-{tag}-" in wheels[0] and "mujoco_core-4.0.1" in wheels[0]
    assert not [n for n in names if n.split("/")[0] in ("tests", "samples", "benchmarks", "packaging", ".ci")]
    assert not [n for n in names if "__pycache__" in n or n.endswith((".pyc", ".blend", "Makefile"))]
    assert manifest["platforms"] == [PLATFORM]
    vmin, vmax = build_extension.LINES[LINE]
    assert manifest["blender_version_min"] == vmin and manifest.get("blender_version_max") == vmax
    import bpy

    version = ".".join(str(v) for v in bpy.app.version)
    parse = lambda v: tuple(int(x) for x in v.split("."))  # noqa: E731
    assert parse(vmin) <= parse(version) and (vmax is None or parse(version) < parse(vmax))


def test_this_lines_validator_accepts_the_zip(built_zip):
    done = subprocess.run([sys.executable, build_extension.builder_path(), "validate", built_zip],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stdout + done.stderr


def test_install_build_bake_and_reenable_with_the_bundled_mujoco(built_zip, tmp_path):
    user = tmp_path / "user"
    user.mkdir()
    out = tmp_path / "seen.json"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["BLENDER_USER_RESOURCES"] = str(user)
    sample = tmp_path / "gesture.blend"
    sample.write_bytes(SAMPLE.read_bytes())
    done = subprocess.run([sys.executable, str(ROOT / "tests" / "extension_session.py"), built_zip, str(sample),
                           str(out)], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert out.exists(), done.stdout[-3000:] + done.stderr[-3000:]
    seen = json.loads(out.read_text())
    assert seen["dev_mujoco_dirs"], "the development mujoco should exist to be hidden"
    assert seen["mujoco_before_install"] == "hidden"
    assert seen["install"] == ["FINISHED"] and seen["enabled_after_install"]
    assert os.path.realpath(seen["mujoco_file"]).startswith(os.path.realpath(user))
    assert seen["mujoco_modules_outside_extension"] == []
    assert not seen["development_package_imported"]
    assert seen["handlers_after_install"] == dict.fromkeys(HANDLERS, 1)
    assert seen["detect"] == ["FINISHED"] and seen["build"] == ["FINISHED"] and seen["bake"] == ["FINISHED"]
    assert seen["model_bytes"] > 10000 and "relaxed" in seen["baked_action"]
    for cycle in seen["cycles"]:
        assert cycle["off"] == {"handlers": dict.fromkeys(HANDLERS, 0), "property": False, "operators": False}
        assert cycle["on"] == {"handlers": dict.fromkeys(HANDLERS, 1), "property": True, "operators": True}
    assert seen["live_after_reenable_changed_bones"] >= 10
    assert "Traceback" not in done.stderr, done.stderr[-3000:]
