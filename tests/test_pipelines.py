"""Pipelines: the scripting API, `build`, `bake` on stored models, `bake-many`, --preroll units,
progress on a terminal, and the Open Job Description farm template (checked and run)."""

import json
import os
import pathlib
import pty
import re
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import ROOT, SAMPLE, reopen  # noqa: E402

from relaxed_hand_addon import __version__, api, batch, cli  # noqa: E402
from relaxed_hand_addon.core.errors import RelaxedHandError  # noqa: E402

pytestmark = pytest.mark.blender
TEMPLATE = ROOT / "farm" / "relaxed_hand_bake.yaml"
KEYS_PER_FRAME = 16 * 4  # one hand: 16 mapped bones, quaternion channels


def env():
    return {**os.environ, "PYTHONPATH": str(ROOT)}


def run_cli(*args, cwd=None, **kw):
    return subprocess.run([sys.executable, "-m", "relaxed_hand_addon", *map(str, args)], capture_output=True,
                          text=True, env=env(), cwd=cwd or ROOT, **kw)


def hand_of(obj, side):
    return next(h for h in obj.relaxed_hand.hands if h.side == side)


def test_version_is_the_manifests():
    for name in ("blender_manifest.toml", "pyproject.toml"):
        text = (ROOT / name).read_text()
        assert re.search(r'^version = "([^"]+)"', text, re.M).group(1) == __version__, name


# --- the scripting API ------------------------------------------------------------------


def readme_example():
    text = (ROOT / "README.md").read_text()
    block = text.split("<!-- api-example -->", 1)[1].split("<!-- /api-example -->", 1)[0]
    return block.split("```python", 1)[1].split("```", 1)[0]


def test_readme_api_example_runs_as_written(tmp_path):
    code = readme_example()
    assert "register(" not in code  # the API registers the add-on itself
    shutil.copy(SAMPLE, tmp_path / "gesture.blend")
    # PWD as a shell sets it: Blender 4.5 resolves relative paths against $PWD.
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={**env(), "PWD": str(tmp_path)}, cwd=tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    # The example's prints, not Blender's own lines (timestamped logs, "Info:", "Warning:", ...).
    lines = [line for line in out.stdout.splitlines()
             if re.match(r"^[\[{\-\d]", line) and not re.match(r"^\d\d:\d\d\.\d+ ", line)]
    assert lines[0] == "['left', 'right']"
    built = eval(lines[1])  # {'right': seconds}
    assert list(built) == ["right"] and built["right"] > 0
    assert lines[2] == "['right']"
    keys, seconds, action = lines[3].split(" ", 2)
    assert int(keys) == KEYS_PER_FRAME * 48 and float(seconds) > 0 and action == "metarigAction relaxed"
    assert abs(float(lines[4])) < 0.25  # the calibration residual of a Table 2 angle
    assert (tmp_path / "gesture_relaxed.blend").exists()


def test_api_uses_stored_models_and_takes_plain_values(built_file, tmp_path, monkeypatch):
    obj = reopen(built_file)
    original = obj.animation_data.action
    assert api.build("metarig", hands="right").up_to_date == ["right"]
    result = api.bake(obj, hands="left", frames=(1, 10))
    assert result.built == {} and result.up_to_date == ["left"]
    assert result.keys_written == KEYS_PER_FRAME * 10 and result.bake["frames"] == [1, 10]
    assert result.hands["left"]["built"] is False and result.hands["left"]["build_seconds"] is None
    assert api.restore(obj) == original and obj.animation_data.action == original
    # Pre-roll: frames by default, seconds with "s", at the scene's 24 fps.
    for preroll, seconds in ((12, 0.5), ("12f", 0.5), ("0.25s", 0.25), ("1.0 s", 1.0)):
        rep = api.bake(obj, hands=["right"], mode="dynamic", frames=(1, 3), preroll=preroll)
        assert rep.bake["preroll_seconds"] == pytest.approx(seconds), preroll
        api.restore(obj)
    both = api.bake(obj, hands="both", frames=(1, 2))
    assert sorted(both.bake["hands"]) == ["left", "right"] and both.keys_written == 2 * KEYS_PER_FRAME * 2
    api.restore(obj)
    # Live on and off through the API.
    assert api.live(obj, hands="right", on=True) == ["right"] and hand_of(obj, "right").enabled
    assert api.live(obj, hands="right", on=True) == []  # already on
    assert api.live(obj, hands="right", on=False) == ["right"] and not hand_of(obj, "right").enabled
    # A forced rebuild: the figure in the result is the one in the status line.
    forced = api.build(obj, hands="right", force=True, grid_step=10)
    assert list(forced.built) == ["right"] and f"in {forced.built['right']:.1f} s" in hand_of(obj, "right").status
    assert forced.hands["right"]["build_seconds"] == forced.built["right"]
    # The build left its model decoded from what it stored, and compiled: the bake right after
    # decodes and compiles nothing, and uses the file's model (float32 grid) exactly.
    from relaxed_hand_addon.blender.common import model_store
    from relaxed_hand_addon.core.hand import mjcf

    work = []
    real_decode, real_compile = model_store.core.model_from_bytes, mjcf.compile_model
    monkeypatch.setattr(model_store.core, "model_from_bytes",
                        lambda *a, **k: work.append("decode") or real_decode(*a, **k))
    monkeypatch.setattr(mjcf, "compile_model", lambda *a, **k: work.append("compile") or real_compile(*a, **k))
    assert api.bake(obj, hands="right", mode="dynamic", frames=(1, 3)).keys_written == 3 * KEYS_PER_FRAME
    assert work == []
    hand = hand_of(obj, "right")
    primed = model_store.decode(model_store.read_blob(hand), hand.model_id)
    stored = real_decode(model_store.read_blob(hand))
    inc, rot = np.radians([-60.0, 10.0, 45.0]), np.radians([0.0, 90.0, -150.0])
    assert np.array_equal(primed.lookup_many(inc, rot), stored.lookup_many(inc, rot))
    api.restore(obj)


@pytest.mark.parametrize("call,message", [
    (lambda obj: api.bake(obj, hands="middle"), "'middle' is not a hand"),
    (lambda obj: api.bake(obj, mode="kinematic", preroll="12f"), "dynamic bakes only"),
    (lambda obj: api.bake(obj, mode="dynamic", preroll="2x"), "not a duration"),
    (lambda obj: api.bake(obj, mode="dynamic", preroll="90s"), "at most 60 s"),
    (lambda obj: api.bake(obj, mode="wobbly"), "unknown"),
    (lambda obj: api.bake(obj, frames=(9, 3)), "ends before it starts"),
    (lambda obj: api.build(obj, grid_step=7), "not offered"),
    (lambda obj: api.build(obj, passive="linear"), "unknown"),
    (lambda obj: api.build("camera"), "not an armature"),
    (lambda obj: api.detect("nobody"), "no object named"),
])
def test_api_bad_values_are_one_sentence_and_change_nothing(built_file, call, message):
    obj = reopen(built_file)
    action = obj.animation_data.action
    models = [h.model_id for h in obj.relaxed_hand.hands]
    with pytest.raises(RelaxedHandError, match=message):
        call(obj)
    assert obj.animation_data.action == action and [h.model_id for h in obj.relaxed_hand.hands] == models


# --- build, then bake on stored models ---------------------------------------------------


def test_build_command_then_bake_uses_the_stored_models(tmp_path, capsys):
    shot = tmp_path / "shot.blend"
    shutil.copy(SAMPLE, shot)
    built, report = tmp_path / "built.blend", tmp_path / "build.json"
    assert cli.main(["build", str(shot), "-o", str(built), "--hands", "right", "--grid-step", "10",
                     "--report", str(report)]) == 0
    data = json.loads(report.read_text())
    (hand,) = data["hands"]
    assert hand["side"] == "right" and hand["built"] and hand["grid_step_deg"] == 10
    assert data["relaxed_hand"] == __version__
    capsys.readouterr()
    # info prints the same build time as the report.
    assert cli.main(["info", str(built)]) == 0
    assert f"grid 19x36 at 10 deg, in {hand['build_seconds']:.1f} s" in capsys.readouterr().out
    # A bake of the built file builds nothing and reports no build figures.
    out, report2 = tmp_path / "baked.blend", tmp_path / "bake.json"
    assert cli.main(["bake", str(built), "-o", str(out), "--hands", "right", "--frames", "1:5",
                     "--report", str(report2)]) == 0
    printed = capsys.readouterr().out
    assert "(stored models)" in printed and "Built for" not in printed
    (hand2,) = json.loads(report2.read_text())["hands"]
    assert hand2["built"] is False and hand2["build_seconds"] is None
    # Building again: up to date, unless forced or the settings change.
    assert cli.main(["build", str(built), "-o", str(tmp_path / "again.blend"), "--hands", "right"]) == 0
    assert "right: the stored model is up to date" in capsys.readouterr().out
    assert cli.main(["build", str(built), "-o", str(tmp_path / "again.blend"), "--hands", "right",
                     "--grid-step", "6", "--report", str(report)]) == 0
    assert "grid is 10 degrees, 6 asked: rebuilding" in capsys.readouterr().out
    assert json.loads(report.read_text())["hands"][0]["grid_step_deg"] == 6
    assert shot.stat().st_size == SAMPLE.stat().st_size  # the input is never modified


@pytest.mark.parametrize("argv,message", [
    (["bake", "{built}", "-o", "{out}", "--preroll", "24f"], "--preroll applies to dynamic bakes only"),
    (["bake", "{built}", "-o", "{out}", "--mode", "kinematic", "--preroll", "0"], "dynamic bakes only"),
    (["bake", "{built}", "-o", "{out}", "--mode", "dynamic", "--preroll", "2x"], "bad --preroll '2x'"),
    (["build", "{built}", "-o", "{out}", "--grid-step", "7"], "not offered"),
    (["build", "{built}", "-o", "{built}"], "input is never modified"),
    (["bake-many", "--out-dir", "{tmp}"], "no shots given"),
    (["bake-many", "{built}", "{tmp}/other/built.blend", "--out-dir", "{tmp}/o"], "distinct file names"),
    (["bake-many", "{built}", "--out-dir", "{tmp}/o", "--jobs", "0"], "bad --jobs"),
    (["bake-many", "--shot-list", "{tmp}/none.txt", "--out-dir", "{tmp}/o"], "does not exist"),
    (["bake-many", "{built}", "--out-dir", "{tmp}/o", "--preroll", "1s"], "dynamic bakes only"),
])
def test_pipeline_errors_are_one_line(built_file, tmp_path, argv, message, capsys):
    argv = [a.replace("{built}", built_file).replace("{out}", str(tmp_path / "o.blend")).replace("{tmp}", str(tmp_path))
            for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("relaxed_hand: error:") and message in err[0], err


def test_dynamic_preroll_in_frames_and_seconds(built_file, tmp_path):
    for text, seconds in (("12f", 0.5), ("0.75s", 0.75)):
        report = tmp_path / "r.json"
        assert cli.main(["bake", built_file, "-o", str(tmp_path / "o.blend"), "--hands", "right", "--mode", "dynamic",
                         "--frames", "1:3", "--preroll", text, "--report", str(report)]) == 0
        assert json.loads(report.read_text())["bakes"][0]["preroll_seconds"] == pytest.approx(seconds)


# --- bake-many ---------------------------------------------------------------------------


def shots(built_file, folder, names):
    folder.mkdir(exist_ok=True)
    for name in names:
        shutil.copy(built_file, folder / name)
    return [folder / n for n in names]


def test_bake_many_bakes_in_parallel_skips_what_is_up_to_date_and_reports_failures(built_file, tmp_path):
    good = shots(built_file, tmp_path / "in", ["sh010.blend", "sh020.blend"])
    broken = tmp_path / "in" / "sh030.blend"
    broken.write_text("not a blend file")
    missing = tmp_path / "in" / "sh040.blend"
    listing = tmp_path / "in" / "shots.txt"
    listing.write_text("# the shots\nsh010.blend\n\nsh020.blend  # the second\n")
    out_dir, report = tmp_path / "out", tmp_path / "many.json"
    res = run_cli("bake-many", *good, broken, missing, "--out-dir", out_dir, "--jobs", "2", "--hands", "right",
                  "--report", report)
    assert res.returncode == 1, res.stderr[-3000:]
    data = json.loads(report.read_text())
    status = {pathlib.Path(s["input"]).name: s for s in data["shots"]}
    assert data["jobs"] == 2 and (data["baked"], data["skipped"], data["failed"]) == (2, 0, 2)
    assert status["sh010.blend"]["status"] == "baked" and status["sh020.blend"]["status"] == "baked"
    assert status["sh010.blend"]["report"]["bakes"][0]["keys_written"] == KEYS_PER_FRAME * 250
    assert "cannot open" in status["sh030.blend"]["reason"] and "does not exist" in status["sh040.blend"]["reason"]
    assert sorted(p.name for p in out_dir.iterdir() if p.suffix == ".blend") == ["sh010.blend", "sh020.blend"]
    errors = [line for line in res.stderr.splitlines() if line.startswith("relaxed_hand: error:")]
    assert len(errors) == 2 and any("sh030.blend" in e for e in errors)
    assert re.search(r"^\[ ?\d/4\] sh010.blend: baked 16000 keys in [\d.]+ s -> ", res.stdout, re.M), res.stdout
    assert "2 baked, 0 skipped, 2 failed" in res.stdout and "\r" not in res.stdout  # not a terminal: plain lines
    assert (out_dir / ".relaxed_hand" / "sh030.blend.log").read_text()  # the failed worker's output is kept
    # Again from the shot list: both outputs are up to date.
    mtime = (out_dir / "sh010.blend").stat().st_mtime_ns
    res = run_cli("bake-many", "--shot-list", listing, "--out-dir", out_dir, "--hands", "right", "--report", report)
    assert res.returncode == 0, res.stderr[-3000:]
    data = json.loads(report.read_text())
    assert (data["baked"], data["skipped"]) == (0, 2) and (out_dir / "sh010.blend").stat().st_mtime_ns == mtime
    assert data["shots"][0]["report"]["bakes"][0]["keys_written"] == KEYS_PER_FRAME * 250  # from its record
    # An edited input, other options, or --force bake again.
    time.sleep(0.01)
    os.utime(good[1])
    res = run_cli("bake-many", *good, "--out-dir", out_dir, "--hands", "right", "--report", report)
    data = json.loads(report.read_text())
    assert [s["status"] for s in data["shots"]] == ["skipped", "baked"], res.stdout
    res = run_cli("bake-many", good[0], "--out-dir", out_dir, "--hands", "right", "--mode", "dynamic",
                  "--preroll", "6f", "--report", report)
    assert res.returncode == 0 and json.loads(report.read_text())["baked"] == 1, res.stderr[-3000:]
    res = run_cli("bake-many", good[0], "--out-dir", out_dir, "--hands", "right", "--mode", "dynamic",
                  "--preroll", "6f", "--force", "--report", report)
    assert json.loads(report.read_text())["shots"][0]["report"]["bakes"][0]["mode"] == "dynamic"
    assert json.loads(report.read_text())["baked"] == 1


def test_up_to_date_needs_the_same_version_options_and_input(built_file, tmp_path):
    (shot_path,) = shots(built_file, tmp_path, ["a.blend"])
    (shot,) = batch.plan([str(shot_path)], str(tmp_path / "out"))
    options = {"mode": "kinematic", "hands": "right", "preroll": None, "passive": None}
    assert not batch.up_to_date(shot, options)  # nothing baked yet
    os.makedirs(tmp_path / "out" / batch.RECORDS)
    shutil.copy(shot_path, shot.output)
    runner = batch.Batch([shot], options, 1, ["true"])
    runner._write_record(shot)
    assert batch.up_to_date(shot, options)
    assert not batch.up_to_date(shot, {**options, "mode": "dynamic"})
    record = json.loads(pathlib.Path(batch.record_path(shot)).read_text())
    pathlib.Path(batch.record_path(shot)).write_text(json.dumps({**record, "relaxed_hand": "0.0.1"}))
    assert not batch.up_to_date(shot, options)  # baked by another version of the add-on
    runner._write_record(shot)
    with open(shot.output, "ab") as f:
        f.write(b"x")  # the output replaced by something else
    assert not batch.up_to_date(shot, options)


def test_worker_command():
    assert batch.worker_command("/opt/blender 4.5/blender -b -c relaxed_hand")[0] == "/opt/blender"
    assert batch.worker_command("'/opt/blender 4.5/blender' -b")[0] == "/opt/blender 4.5/blender"
    assert batch.worker_command(None)[1:] in (["-m", "relaxed_hand_addon"], ["-b", "--python-exit-code", "2", "-c",
                                                                             "relaxed_hand"])


# --- progress ----------------------------------------------------------------------------


class Screen:
    def __init__(self, tty):
        self.tty, self.text = tty, ""

    def isatty(self):
        return self.tty

    def write(self, s):
        self.text += s

    def flush(self):
        pass


def test_progress_bar_on_a_terminal_and_plain_lines_elsewhere():
    from relaxed_hand_addon.progress import Progress

    now = [0.0]
    screen = Screen(True)
    with Progress("baking", stream=screen, clock=lambda: now[0]) as bar:
        for k in range(1, 5):
            now[0] = 2.0 * k
            bar.update(k / 8, "shot")
        bar.line("sh010: baked")
    assert "\rbaking [############............]  50%  ETA 8 s  shot" in screen.text
    assert screen.text.endswith("\r") and "sh010: baked\n" in screen.text
    log = Screen(False)
    with Progress("baking", stream=log, clock=lambda: now[0]) as bar:
        now[0] += 4.0
        bar.update(0.2)
        bar.line("one")
        now[0] += 7.0
        bar.update(0.5)
    assert "\r" not in log.text and log.text == "one\nbaking: 50%, ETA 11 s\n"


def test_a_terminal_shows_the_bar_while_baking(built_file, tmp_path):
    # The real command under a pseudo-terminal: the bar is drawn and erased; the result lines stay.
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "relaxed_hand_addon", "bake", built_file, "-o",
                             str(tmp_path / "o.blend"), "--hands", "right", "--mode", "dynamic", "--frames", "1:120"],
                            stdin=slave, stdout=slave, stderr=subprocess.PIPE, env=env(), cwd=ROOT)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:
            break
        if not data:
            break
        chunks.append(data)
    proc.wait(timeout=120)
    os.close(master)
    text = b"".join(chunks).decode(errors="replace")
    assert proc.returncode == 0, proc.stderr.read()[-2000:]
    assert re.search(r"\rbaking built\.blend \[#*\.*\] +\d+%  ETA", text), text[-2000:]
    assert "metarig: baked dynamic right frames 1-120" in text


# --- the farm template -------------------------------------------------------------------


def openjd():
    found = shutil.which("openjd", path=os.path.dirname(sys.executable) + os.pathsep + os.environ.get("PATH", ""))
    assert found, "openjd-cli is a test dependency (make venv installs it)"
    return found


def test_openjd_template_passes_openjd_check():
    res = subprocess.run([openjd(), "check", str(TEMPLATE)], capture_output=True, text=True)
    assert res.returncode == 0 and "passes validation checks" in res.stdout, res.stdout + res.stderr


def test_openjd_run_bakes_two_shots_and_writes_the_summary(built_file, tmp_path):
    good = shots(built_file, tmp_path / "shots dir", ["sh010.blend", "sh020.blend"])
    out_dir = tmp_path / "baked"
    params = {"ShotFiles": [str(p) for p in good], "OutputDir": str(out_dir), "Mode": "dynamic",
              "Hands": "right", "Preroll": "6f", "RelaxedHandCommand": f"'{sys.executable}' -m relaxed_hand_addon"}
    res = subprocess.run([openjd(), "run", str(TEMPLATE), "-p", json.dumps(params)], capture_output=True, text=True,
                         env=env(), cwd=tmp_path, timeout=400)
    assert res.returncode == 0 and "Session ended successfully" in res.stdout, (res.stdout + res.stderr)[-4000:]
    assert re.search(r"Chunks run: 3|Tasks run: 3", res.stdout), res.stdout[-1000:]  # two shots + the summary
    summary = json.loads((out_dir / "relaxed_hand_summary.json").read_text())
    assert [pathlib.Path(s["input"]).name for s in summary["shots"]] == ["sh010.blend", "sh020.blend"]
    assert summary["failed"] == 0 and summary["baked"] + summary["skipped"] == 2
    for shot in summary["shots"]:
        bake = shot["report"]["bakes"][0]
        assert bake["mode"] == "dynamic" and bake["preroll_seconds"] == pytest.approx(0.25)
        assert bake["keys_written"] == KEYS_PER_FRAME * 250 and pathlib.Path(shot["output"]).is_file()
    assert sorted(p.name for p in out_dir.glob("*.blend")) == ["sh010.blend", "sh020.blend"]


def test_model_cache_builds_a_hand_once_for_many_shots(built_file, tmp_path):
    from relaxed_hand_addon.blender.common import built_hands

    cache = tmp_path / "models"
    obj = reopen(built_file)
    first = api.build(obj, hands="right", force=True, model_cache=str(cache))
    assert list(first.built) == ["right"] and first.from_cache == [] and len(list(cache.glob("*.rhand"))) == 1
    model_id = hand_of(obj, "right").model_id
    km = built_hands.built_hand(obj, hand_of(obj, "right"))[0]
    # Another shot of the same character: loaded, not built, and the same model.
    obj = reopen(built_file)
    again = api.build(obj, hands="right", force=True, model_cache=str(cache))
    assert again.built == {} and again.from_cache == ["right"] and again.hands["right"]["from_cache"]
    assert "from the model cache (built in" in hand_of(obj, "right").status
    loaded = built_hands.built_hand(obj, hand_of(obj, "right"))[0]
    assert (loaded.angles == km.angles).all() and loaded.hand.damping_factors == km.hand.damping_factors
    assert hand_of(obj, "right").model_id == model_id  # the same bytes stored in the file
    # Other settings are another model: built, and added.
    other = api.build(obj, hands="right", tenodesis=False, model_cache=str(cache))
    assert list(other.built) == ["right"] and len(list(cache.glob("*.rhand"))) == 2
    # A damaged cache file is a miss, built over.
    for p in cache.glob("*.rhand"):
        p.write_bytes(p.read_bytes()[:1000])
    obj = reopen(built_file)
    assert list(api.build(obj, hands="right", force=True, model_cache=str(cache)).built) == ["right"]


def test_a_failure_of_both_hands_names_both():
    from relaxed_hand_addon import api

    why = "The static equilibrium did not converge at inclination 32 deg."
    assert api.failures({"left": why, "right": why}) == f"both hands: {why}"
    assert api.failures({"left": "A.", "right": "B."}) == "the left hand: A.; the right hand: B."
    assert api.failures({"right": "B."}) == "the right hand: B."
