"""The core never imports Blender, directly or through another module."""

import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]

GUARD = r"""
import importlib, importlib.abc, pkgutil, sys
class NoBlender(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("bpy", "mathutils", "bmesh", "bpy_extras", "gpu"):
            raise ImportError("core imported " + name)
        return None
sys.meta_path.insert(0, NoBlender())
import relaxed_hand_addon.core as core
names = [m.name for m in pkgutil.walk_packages(core.__path__, "relaxed_hand_addon.core.")]
for n in names:
    importlib.import_module(n)
loaded = sorted(m for m in sys.modules if m.split(".")[0] in ("bpy", "mathutils"))
assert not loaded, loaded
print(len(names))
"""


def test_core_modules_import_without_blender():
    out = subprocess.run([sys.executable, "-c", GUARD], cwd=ROOT, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.strip()) >= 10  # every core module was imported


def test_guard_catches_a_blender_import(tmp_path):
    # The guard itself must fail on a module that imports bpy.
    pkg = tmp_path / "fake_pkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("import bpy\n")
    code = GUARD.replace("import relaxed_hand_addon.core as core", "import fake_pkg as core")
    code = code.replace('names = [m.name for m in pkgutil.walk_packages(core.__path__, "relaxed_hand_addon.core.")]', "names = []")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True)
    assert out.returncode != 0 and "core imported bpy" in out.stderr


def test_core_source_has_no_blender_import_statement():
    for path in (ROOT / "relaxed_hand_addon" / "core").rglob("*.py"):
        for line in path.read_text().splitlines():
            stripped = line.strip()
            assert not stripped.startswith(("import bpy", "from bpy", "import mathutils", "from mathutils")), path
