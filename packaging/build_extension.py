"""Build the installable extension zips (what ``make extension`` runs).

The top-level ``blender_manifest.toml`` is the one source of the extension's
metadata.  For each Python line this stages what ships (the manifest, the
package's files with ``__init__.py`` at the top, and the MuJoCo wheels),
completes the staged manifest with the line's Blender range, platforms and
wheels, and calls Blender's own builder (``blender_ext.py build
--split-platforms``, the code behind ``blender --command extension build``),
then ``blender_ext.py validate`` on every zip.

Blender keeps one wheel per package, so a zip holds the wheels of one Python
line only and its ``blender_version_min``/``max`` say which Blenders run it.

    python packaging/build_extension.py [--lines 3.11,3.13] [--platforms linux-x64,...]
                                        [--output-dir dist] [--wheels-dir build/wheels]
"""

import argparse
import glob
import os
import re
import shutil
import subprocess
import sys
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = os.path.join(ROOT, "relaxed_hand_addon")
MANIFEST = os.path.join(ROOT, "blender_manifest.toml")

MUJOCO = "mujoco-core==4.0.1"

# Python line -> the Blender versions that run it ([min, max), max exclusive as Blender reads it).
LINES = {
    "3.11": ("4.5.0", "5.1.0"),
    "3.13": ("5.1.0", None),
}

# Blender platform -> the pip platform tag whose wheel it takes.  mujoco-core 4.0.1 publishes no
# wheel for Intel macOS or Windows on ARM, so those platforms are not built.  The manifest's
# ``platforms`` says which of these ship.
PIP_PLATFORM = {
    "linux-x64": "manylinux_2_28_x86_64",
    "macos-arm64": "macosx_11_0_arm64",
    "windows-x64": "win_amd64",
}


class BuildError(Exception):
    """A build step failed; the message says which."""


def builder_path():
    """Blender's extension CLI inside the bpy module this interpreter imports (without importing bpy)."""
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    if spec is None or not spec.submodule_search_locations:
        raise BuildError("the bpy module is not installed in this Python (run make venv)")
    found = glob.glob(os.path.join(spec.submodule_search_locations[0], "*", "scripts", "addons_core",
                                   "bl_pkg", "cli", "blender_ext.py"))
    if not found:
        raise BuildError("Blender's blender_ext.py was not found inside the bpy module")
    return found[0]


def download_wheel(line, platform, wheels_dir):
    """The mujoco-core wheel of one Python line and platform (downloaded once, then reused)."""
    tag = "cp" + line.replace(".", "")
    folder = os.path.join(wheels_dir, f"{tag}-{platform}")
    have = glob.glob(os.path.join(folder, "mujoco_core-*.whl"))
    if not have:
        os.makedirs(folder, exist_ok=True)
        cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
               "--platform", PIP_PLATFORM[platform], "--python-version", line, "--implementation", "cp",
               "--dest", folder, MUJOCO]
        done = subprocess.run(cmd, capture_output=True, text=True)
        have = glob.glob(os.path.join(folder, "mujoco_core-*.whl"))
        if done.returncode or not have:
            last = (done.stderr.strip().splitlines() or ["no output"])[-1]
            raise BuildError(f"pip could not download {MUJOCO} for Python {line} on {platform}: {last}")
    return have[0]


def staged_manifest(text, line, platforms, wheels):
    """The top-level manifest text completed for one Python line."""
    vmin, vmax = LINES[line]
    extra = [f'blender_version_min = "{vmin}"']
    if vmax:
        extra.append(f'blender_version_max = "{vmax}"')
    extra.append("wheels = [\n" + "".join(f'  "./wheels/{os.path.basename(w)}",\n' for w in wheels) + "]")
    out, n = re.subn(r'^blender_version_min\s*=.*$', "\n".join(extra), text, count=1, flags=re.M)
    if n != 1:
        raise BuildError("blender_manifest.toml has no blender_version_min line")
    line_text = "platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]"
    out, n = re.subn(r'^platforms\s*=.*$', line_text, out, count=1, flags=re.M)
    if n != 1:
        raise BuildError("blender_manifest.toml has no one-line platforms list")
    parsed = tomllib.loads(out)
    assert parsed["blender_version_min"] == vmin and parsed["platforms"] == list(platforms)
    assert len(parsed["wheels"]) == len(wheels)
    return out


def stage(line, platforms, wheels_dir, stage_dir):
    """Copy what ships into ``stage_dir``: manifest, package files, wheels."""
    if os.path.isdir(stage_dir):
        shutil.rmtree(stage_dir)
    shutil.copytree(PACKAGE, stage_dir, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    os.makedirs(os.path.join(stage_dir, "wheels"))
    wheels = []
    for platform in platforms:
        src = download_wheel(line, platform, wheels_dir)
        wheels.append(shutil.copy2(src, os.path.join(stage_dir, "wheels")))
    with open(MANIFEST, encoding="utf-8") as f:
        text = f.read()
    with open(os.path.join(stage_dir, "blender_manifest.toml"), "w", encoding="utf-8") as f:
        f.write(staged_manifest(text, line, platforms, wheels))


def _run_builder(builder, *args):
    done = subprocess.run([sys.executable, builder, *args], capture_output=True, text=True)
    if done.returncode:
        raise BuildError(f"blender_ext.py {args[0]} failed: {(done.stdout + done.stderr).strip()}")
    return done.stdout


def zip_name(version, line, platform):
    """``relaxed_hand-0.1.0-py3.13-linux_x64.zip``: the Python line tells the Blender range."""
    return f"relaxed_hand-{version}-py{line}-{platform.replace('-', '_')}.zip"


def build(lines, platforms, output_dir, wheels_dir, builder=None, log=print):
    """Build and validate the zips; returns their paths."""
    builder = builder or builder_path()
    with open(MANIFEST, "rb") as f:
        version = tomllib.load(f)["version"]
    os.makedirs(output_dir, exist_ok=True)
    made = []
    for line in lines:
        stage_dir = os.path.join(ROOT, "build", "extension", f"py{line}")
        stage(line, platforms, wheels_dir, stage_dir)
        base = os.path.join(os.path.abspath(output_dir), f"relaxed_hand-{version}-py{line}.zip")
        _run_builder(builder, "build", "--source-dir", stage_dir, "--output-filepath", base,
                     "--split-platforms")
        for platform in platforms:
            path = os.path.join(os.path.abspath(output_dir), zip_name(version, line, platform))
            if not os.path.isfile(path):
                raise BuildError(f"the builder did not write {path}")
            _run_builder(builder, "validate", path)
            log(f"built and validated {os.path.relpath(path, ROOT)} ({os.path.getsize(path) / 1e6:.1f} MB)")
            made.append(path)
    return made


def manifest_platforms():
    """The platforms the top-level manifest ships (each must have a known MuJoCo wheel)."""
    with open(MANIFEST, "rb") as f:
        platforms = tomllib.load(f).get("platforms", [])
    unknown = [p for p in platforms if p not in PIP_PLATFORM]
    if unknown or not platforms:
        raise BuildError(f"blender_manifest.toml lists platforms without a MuJoCo wheel: {unknown or 'none'}")
    return platforms


def _csv(text, known, what):
    items = [s.strip() for s in text.split(",") if s.strip()]
    bad = [s for s in items if s not in known]
    if bad or not items:
        raise BuildError(f"unknown {what} {', '.join(bad) or text!r}: use {', '.join(known)}")
    return items


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lines", default=",".join(LINES), help="Python lines (default: all)")
    parser.add_argument("--platforms", help="Blender platforms (default: the manifest's)")
    parser.add_argument("--output-dir", default=os.path.join(ROOT, "dist"))
    parser.add_argument("--wheels-dir", default=os.path.join(ROOT, "build", "wheels"))
    args = parser.parse_args(argv)
    try:
        shipped = manifest_platforms()
        platforms = _csv(args.platforms, shipped, "platform") if args.platforms else shipped
        build(_csv(args.lines, LINES, "Python line"), platforms, args.output_dir, args.wheels_dir)
    except BuildError as exc:
        print(f"build_extension: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
