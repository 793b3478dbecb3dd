"""#8 Reliability: bad input gets one clear sentence, nothing the animator made is lost,
the physics never blows up.  Headless, through the real operators and command line."""

import hashlib
import json
import math
import os
import threading
import subprocess
import sys

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import activate, file_state, open_sample, register_addon, reopen  # noqa: E402

from relaxed_hand_addon.blender.common import anim_compat
from relaxed_hand_addon.blender.common import armature
from relaxed_hand_addon.blender.common import pose_writing
from relaxed_hand_addon.blender.common import poser
from relaxed_hand_addon.blender.bake import baking
from relaxed_hand_addon.blender.build import building
from relaxed_hand_addon.blender.common import built_hands
from relaxed_hand_addon.blender.live import handlers as live
from relaxed_hand_addon.blender.common import model_store
from relaxed_hand_addon import cli, core
from relaxed_hand_addon.core.hand import dofs

pytestmark = pytest.mark.blender
GRID = "10"  # these tests check behaviour, not accuracy: the coarsest grid builds fastest


def hand_of(obj, side):
    return next(h for h in obj.relaxed_hand.hands if h.side == side)


def sha(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def one_line_error(argv, capsys):
    capsys.readouterr()
    rc = cli.main(argv)
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("relaxed_hand: error: "), (rc, err)
    return err[0]


def mapped_pose(obj, side):
    rig_hand = built_hands.built_hand(obj, hand_of(obj, side))[1]
    return {n: tuple(pose_writing.get_basis(obj.pose.bones[n])) for n in rig_hand.mapping.bones()[1:]}


def poses_close(a, b, tol=1e-5):
    return all(min(np.abs(np.subtract(a[n], b[n])).max(), np.abs(np.add(a[n], b[n])).max()) <= tol for n in a)


# --- bad rigs ----------------------------------------------------------------------------------


def _mesh_only(tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    register_addon()
    bpy.ops.mesh.primitive_cube_add()
    return bpy.context.active_object


def _no_hand(tmp_path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    register_addon()
    bpy.ops.object.armature_add()
    return bpy.context.active_object


def _edit_sample(tmp_path, edit):
    register_addon()
    obj = open_sample(tmp_path)
    activate(obj)
    bpy.ops.object.mode_set(mode="EDIT")
    edit(obj.data.edit_bones)
    bpy.ops.object.mode_set(mode="OBJECT")
    return obj


def _degenerate(tmp_path):
    def edit(ebs):
        eb = ebs["f_index.02.R"]
        eb.tail = eb.head + (eb.tail - eb.head).normalized() * 1e-5
    return _edit_sample(tmp_path, edit)


def _nan_rest(tmp_path):
    def edit(ebs):
        ebs["f_index.03.R"].head = (float("nan"), 0.0, 0.0)
    return _edit_sample(tmp_path, edit)


def _non_uniform(tmp_path):
    register_addon()
    obj = open_sample(tmp_path)
    obj.scale = (1.0, 1.0, 1.5)
    bpy.context.view_layer.update()
    activate(obj)
    return obj


# (make the file, UI operator that fails, its message, command-line extra args, command-line message)
BAD_RIGS = {
    "a mesh, not an armature": (_mesh_only, "detect", "Select an armature", ["--armature", "Cube"],
                                "is a mesh, not an armature"),
    "an armature with no hand": (_no_hand, "detect", "No hand was found", ["--armature", "Armature"],
                                 "No hand was found"),
    "a degenerate bone": (_degenerate, "build", "'f_index.02.R' is degenerate", ["--hands", "right"],
                          "'f_index.02.R' is degenerate"),
    "a non-finite rest bone": (_nan_rest, "detect", "'f_index.0[23].R' has a non-finite rest position", [],
                               "no armature in the file has a hand"),
    "a non-uniform object scale": (_non_uniform, "build", "non-uniform scale", [], "non-uniform scale"),
}


@pytest.mark.parametrize("case", list(BAD_RIGS))
def test_bad_rig_gets_one_sentence_and_nothing_changes(case, tmp_path, capsys):
    make, op, ui_message, cli_args, cli_message = BAD_RIGS[case]
    make(tmp_path)
    path = str(tmp_path / "bad.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    before = file_state()
    with pytest.raises(RuntimeError, match=ui_message) as err:
        getattr(bpy.ops.relaxed_hand, op)(**({"hand_index": -1} if op == "build" else {}))
    assert "Traceback" not in str(err.value)
    assert file_state() == before
    digest = sha(path)
    out = tmp_path / "out.blend"
    line = one_line_error(["bake", path, "-o", str(out), *cli_args], capsys)
    assert cli_message in line
    assert sha(path) == digest and not out.exists()


def test_non_finite_pose_is_reported_and_the_hand_stays_as_keyed(built_file, capsys, tmp_path):
    obj = reopen(built_file)
    obj.animation_data.action = None
    pb = obj.pose.bones["forearm.R"]
    pb.rotation_mode = "QUATERNION"
    pb.rotation_quaternion = (float("nan"), 0.0, 0.0, 0.0)
    bpy.context.view_layer.update()
    before = mapped_pose(obj, "right")
    hand = hand_of(obj, "right")
    hand.enabled = True
    bpy.context.scene.frame_set(3)
    assert "non-finite pose" in hand.last_error and "forearm.R" in hand.last_error
    assert poses_close(mapped_pose(obj, "right"), before, 0.0)
    hand.enabled = False
    path = str(tmp_path / "nan_pose.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    line = one_line_error(["bake", path, "-o", str(tmp_path / "o.blend"), "--hands", "right"], capsys)
    assert "non-finite pose" in line


def test_partial_hand_builds_what_it_has_and_says_what_it_skipped(tmp_path, capsys):
    def edit(ebs):
        for name in [n for n in ebs.keys() if n.endswith(".03.R") and n.startswith("f_")] + \
                    ["f_pinky.01.R", "f_pinky.02.R", "thumb.01.R"]:
            for child in ebs[name].children:
                child.use_connect = False
            ebs.remove(ebs[name])
    obj = _edit_sample(tmp_path, edit)
    obj.animation_data.action = None
    assert bpy.ops.relaxed_hand.detect() == {"FINISHED"}
    hand = hand_of(obj, "right")
    hand.grid_step = GRID
    assert bpy.ops.relaxed_hand.build(hand_index=list(obj.relaxed_hand.hands).index(hand)) == {"FINISHED"}
    assert "skipped" in hand.status and "little" in hand.status
    hand.enabled = True
    bpy.context.scene.frame_set(2)
    assert hand.last_error == ""
    pose = mapped_pose(obj, "right")
    assert len(pose) >= 8 and all(np.all(np.isfinite(q)) for q in pose.values())
    hand.enabled = False
    path = str(tmp_path / "partial.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    capsys.readouterr()
    assert cli.main(["info", path]) == 0
    assert "skipped" in capsys.readouterr().out


# --- bad settings ------------------------------------------------------------------------------


def test_set_point_outside_its_range_is_refused_naming_the_joint(built_file):
    obj = reopen(built_file)
    hand = hand_of(obj, "right")
    i = dofs.DOF_INDEX["index_pip_flexion"]
    sp = list(hand.set_points_deg)
    sp[i] = 170.0
    hand.set_points_deg = sp
    before = file_state()
    with pytest.raises(RuntimeError, match="index_pip_flexion|index PIP"):
        bpy.ops.relaxed_hand.build(hand_index=list(obj.relaxed_hand.hands).index(hand))
    assert file_state() == before


def test_deviation_gravity_cannot_produce_is_refused_naming_the_joint():
    geometry = core.default_hand("right")
    with pytest.raises(core.TuningError, match="wrist_flexion|wrist flexion"):
        core.tune(geometry, deviations={"wrist_flexion": -math.radians(40.0)}, passive="paper")


@pytest.mark.parametrize("value, stored", [(0.0, 0.05), (1e6, 100.0)])
def test_extreme_stiffness_scales_are_clamped_and_never_give_nan(built_file, value, stored):
    obj = reopen(built_file)
    obj.animation_data.action = None
    hand = hand_of(obj, "left")
    hand.stiffness_wrist = hand.stiffness_thumb = hand.stiffness_fingers = value
    assert hand.stiffness_wrist == pytest.approx(stored)
    assert bpy.ops.relaxed_hand.build(hand_index=list(obj.relaxed_hand.hands).index(hand)) == {"FINISHED"}
    km, rig_hand, _ = built_hands.built_hand(obj, hand)
    rng = np.random.default_rng(3)
    q = km.lookup_many(np.arcsin(rng.uniform(-1, 1, 500)), rng.uniform(-math.pi, math.pi, 500))
    lo, hi = np.asarray(km.hand.ranges).T
    assert np.all(np.isfinite(q)) and np.all(q >= lo - math.radians(0.5)) and np.all(q <= hi + math.radians(0.5))
    hand.enabled = True
    for f in (1, 60, 120):
        bpy.context.scene.frame_set(f)
        assert all(np.all(np.isfinite(v)) for v in mapped_pose(obj, "left").values())
    assert hand.last_error == ""


def test_influence_outside_0_1_from_a_script_is_clamped(built_file):
    obj = reopen(built_file)
    hand = hand_of(obj, "right")
    scene = bpy.context.scene
    scene.frame_set(80)
    keyed = mapped_pose(obj, "right")
    hand.enabled = True
    hand.influence = 1.0
    scene.frame_set(80)
    relaxed = mapped_pose(obj, "right")
    assert not poses_close(relaxed, keyed, 1e-3)
    for value, expected in ((-3.0, keyed), (7.0, relaxed), (float("nan"), None)):
        try:
            hand.influence = value
        except (ValueError, TypeError):
            continue
        assert 0.0 <= hand.influence <= 1.0 or math.isnan(hand.influence)
        scene.frame_set(80)
        pose = mapped_pose(obj, "right")
        assert all(np.all(np.isfinite(v)) for v in pose.values())
        if expected is not None:
            assert poses_close(pose, expected, 1e-4)
    hand.enabled = False


# --- bad stored data ---------------------------------------------------------------------------


def _future(hand):
    import io
    import zipfile

    arrays = dict(np.load(io.BytesIO(hand.model_data), allow_pickle=False))
    meta = json.loads(str(arrays.pop("metadata")))
    meta["format_version"] += 1
    out = io.BytesIO()
    np.savez(out, metadata=np.array(json.dumps(meta)), **arrays)
    assert zipfile.is_zipfile(io.BytesIO(out.getvalue()))
    hand.model_data = out.getvalue()


def _truncated(hand):
    raw = hand.model_data
    hand.model_data = raw[: len(raw) // 2]


def _flipped(hand):
    raw = bytearray(hand.model_data)
    raw[len(raw) // 2] ^= 0xFF  # one byte of the angles: only the checksum can tell
    hand.model_data = bytes(raw)


def _legacy_not_base64(hand):
    # A text as earlier versions stored it (base64 lines in its body), damaged.
    import base64

    text = base64.b64encode(hand.model_data).decode()
    hand.model_data = b""
    stored = bpy.data.texts.new(model_store.TEXT_PREFIX + "legacy")
    stored.from_string(text[:1000] + "!!" + text[1002:])
    hand.model_text = stored


def _not_bytes(hand):
    hand.model_text[model_store.MODEL_PROPERTY] = "a string someone typed"


STORED = {
    "legacy not base64": (_legacy_not_base64, "corrupted"),
    "not binary": (_not_bytes, "not binary data"),
    "truncated": (_truncated, "truncated|corrupt"),
    "one byte changed": (_flipped, "corrupt"),
    "future version": (_future, "newer"),
}


@pytest.mark.parametrize("case", list(STORED))
def test_broken_stored_model_is_refused_and_the_rig_stays_as_keyed(built_file, case):
    obj = reopen(built_file)
    scene = bpy.context.scene
    hand = hand_of(obj, "right")
    scene.frame_set(80)
    keyed = {pb.name: tuple(pose_writing.get_basis(pb)) for pb in obj.pose.bones}
    edit, message = STORED[case]
    edit(hand)
    try:
        hand.model_id = model_store.blob_key(hand.model_data)
    except core.ModelFileError:  # not even readable as bytes: any key marks the hand built
        hand.model_id = "0" * 40
    built_hands.forget()
    hand.enabled = True
    assert re_search(message, hand.last_error), hand.last_error
    scene.frame_set(80)
    assert re_search(message, hand.last_error), hand.last_error
    assert {pb.name: tuple(pose_writing.get_basis(pb)) for pb in obj.pose.bones} == keyed
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.relaxed_hand.bake(use_scene_range=False, frame_start=1, frame_end=5, hands="right")


def re_search(pattern, text):
    import re

    return re.search(pattern, text) is not None


def test_model_of_another_rig_is_flagged_not_used(built_file):
    obj = reopen(built_file)
    hand = hand_of(obj, "right")
    other = obj.copy()
    other.data = obj.data.copy()
    other.name = "bigger"
    bpy.context.scene.collection.objects.link(other)
    other.animation_data_clear()
    activate(other)
    bpy.ops.object.mode_set(mode="EDIT")
    for eb in other.data.edit_bones:
        eb.head *= 1.2
        eb.tail *= 1.2
    bpy.ops.object.mode_set(mode="OBJECT")
    ohand = hand_of(other, "right")
    ohand.model_data, ohand.model_id, ohand.model_fingerprint = hand.model_data, hand.model_id, hand.model_fingerprint
    built_hands.forget()
    keyed = {pb.name: tuple(pose_writing.get_basis(pb)) for pb in other.pose.bones}
    ohand.enabled = True
    bpy.context.scene.frame_set(10)
    assert "no longer fits" in ohand.last_error
    assert {pb.name: tuple(pose_writing.get_basis(pb)) for pb in other.pose.bones} == keyed


# --- library data ------------------------------------------------------------------------------


def _from_library(path, link):
    """The sample rig of ``path`` linked (or appended) into an empty file, in its scene."""
    register_addon()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    register_addon()
    with bpy.data.libraries.load(path, link=link) as (_, dst):
        dst.objects = ["metarig"]
    obj = dst.objects[0]
    bpy.context.scene.collection.objects.link(obj)
    return obj


def test_linked_refused_override_works_append_keeps_the_model(built_file):
    linked = _from_library(built_file, link=True)
    activate(linked)
    with pytest.raises(RuntimeError, match="linked"):
        bpy.ops.relaxed_hand.detect()
    for op in ("build", "bake"):
        assert not getattr(bpy.ops.relaxed_hand, op).poll()
        with pytest.raises(RuntimeError, match="linked|editable"):
            getattr(bpy.ops.relaxed_hand, op)()
    # A library override is a local, editable rig: live mode and bakes work on it.
    override = linked.override_create(remap_local_usages=True)
    activate(override)
    hand = hand_of(override, "right")
    before = mapped_pose(override, "right")
    hand.enabled = True
    bpy.context.scene.frame_set(80)
    assert hand.last_error == "" and not poses_close(mapped_pose(override, "right"), before, 1e-3)
    hand.enabled = False
    assert bpy.ops.relaxed_hand.bake(use_scene_range=False, frame_start=1, frame_end=20) == {"FINISHED"}
    # Appending copies the rig with its stored models.
    appended = _from_library(built_file, link=False)
    assert appended.library is None and all(h.model_data for h in appended.relaxed_hand.hands)
    for h in appended.relaxed_hand.hands:
        km = built_hands.built_hand(appended, h)[0]
        assert km.step_deg == float(GRID)


# --- interruptions -----------------------------------------------------------------------------


class _Interrupt:
    """Raise ``exc`` on the n-th call of the wrapped function."""

    def __init__(self, fn, n, exc):
        self.fn, self.n, self.exc, self.calls = fn, n, exc, 0

    def __call__(self, *a, **k):
        self.calls += 1
        if self.calls >= self.n:
            raise self.exc
        return self.fn(*a, **k)


def _ours_registered():
    return sum(getattr(h, "__module__", "").startswith("relaxed_hand") for h in bpy.app.handlers.frame_change_post)


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), ValueError("injected failure")])
def test_interrupted_build_leaves_everything_as_before(tmp_path, monkeypatch, exc):
    register_addon()
    obj = open_sample(tmp_path)
    activate(obj)
    before = file_state()
    # Mid-sampling: the equilibrium solver fails on its 40th batch (in the sampler of
    # whichever passive model the hands build: the physiological one by default).
    from relaxed_hand_addon.core.folds import branches
    from relaxed_hand_addon.core.physics import relaxed

    monkeypatch.setattr(branches, "equilibrium", _Interrupt(branches.equilibrium, 40, exc))
    monkeypatch.setattr(relaxed, "equilibrium", _Interrupt(relaxed.equilibrium, 40, exc))
    with pytest.raises(RuntimeError, match="KeyboardInterrupt|injected failure"):
        bpy.ops.relaxed_hand.build(hand_index=-1)
    assert file_state() == before  # not even the detected hands are kept
    monkeypatch.undo()
    # The same through the function the modal build's Esc uses: cancelled half-way.
    bpy.ops.relaxed_hand.detect()
    hand = obj.relaxed_hand.hands[0]
    hand.grid_step = GRID
    before = file_state()
    job = building.new_job(obj, hand)
    seen = []
    with pytest.raises(building.Cancelled):
        building.compute(job, progress=seen.append, cancelled=lambda: len(seen) > 5)
    assert file_state() == before and not hand.model_data


def _other_script(scene, depsgraph=None):
    """A frame handler not the add-on's: bakes evaluate the scene at every frame then."""


@pytest.mark.parametrize("where", ["evaluating the scene", "reading the F-curves", "writing keys"])
def test_interrupted_bake_leaves_everything_as_before(built_file, monkeypatch, where):
    from relaxed_hand_addon.blender.common import scene_reading

    obj = reopen(built_file)
    scene = bpy.context.scene
    scene.frame_set(33)
    actions = set(bpy.data.actions.keys())
    before = file_state()
    if where == "evaluating the scene":
        interrupt = _Interrupt(poser.HandPoser.forearm_frame, 50, KeyboardInterrupt())
        monkeypatch.setattr(poser.HandPoser, "forearm_frame", lambda self, ev: interrupt(self, ev))
        bpy.app.handlers.frame_change_post.append(_other_script)
    elif where == "reading the F-curves":
        monkeypatch.setattr(scene_reading.DirectPose, "read",
                            _Interrupt(scene_reading.DirectPose.read, 1, KeyboardInterrupt()))
    else:
        monkeypatch.setattr(baking, "write_keys", _Interrupt(anim_compat.write_keys, 20, KeyboardInterrupt()))
    try:
        with pytest.raises(RuntimeError, match="KeyboardInterrupt"):
            bpy.ops.relaxed_hand.bake(mode="kinematic")
    finally:
        if _other_script in bpy.app.handlers.frame_change_post:
            bpy.app.handlers.frame_change_post.remove(_other_script)
    monkeypatch.undo()
    assert set(bpy.data.actions.keys()) == actions
    assert file_state() == before
    assert scene.frame_current == 33 and _ours_registered() == 1
    # Esc in the modal bake closes the bake generator: the same clean-up, here in the middle of
    # the simulation (the hands simulated at once in threads of their own, which stop too).
    steps = baking.bake_steps(scene, obj, mode="dynamic")
    while next(steps) <= 0.7:
        pass
    steps.close()
    assert not [t for t in threading.enumerate() if t.name.startswith("relaxed_hand_worker")]
    assert file_state() == before and scene.frame_current == 33 and _ours_registered() == 1


def _undo_context():
    # bpy.ops.ed.undo needs a screen in the context; headless there is none unless given.
    return bpy.context.temp_override(screen=bpy.data.screens[0])


def test_undo_after_a_build_and_after_a_bake_restores_the_previous_state(built_file, tmp_path):
    from relaxed_hand_addon.blender.bake import operators as bake_ops
    from relaxed_hand_addon.blender.build import operators as build_ops
    from relaxed_hand_addon.blender.live import operators as live_ops

    for cls in (*build_ops.CLASSES, *live_ops.CLASSES, *bake_ops.CLASSES):  # every operator that changes data registers an undo step
        if cls is live_ops.RELAXEDHAND_OT_clear_cache:
            assert "UNDO" not in cls.bl_options  # the live cache is not file data: nothing to undo
            continue
        assert {"REGISTER", "UNDO"} <= cls.bl_options, cls.__name__
    obj = reopen(built_file)
    with _undo_context():
        bpy.ops.ed.undo_push(message="opened")
        before = file_state()
        # A bake, then Ctrl+Z.
        assert bpy.ops.relaxed_hand.bake("EXEC_DEFAULT", True, mode="kinematic") == {"FINISHED"}
        assert file_state() != before
        bpy.ops.ed.undo()
        assert file_state() == before
        # A rebuild with another grid, then Ctrl+Z: the previous models are back.
        obj = bpy.data.objects["metarig"]
        activate(obj)
        ids = [h.model_id for h in obj.relaxed_hand.hands]
        obj.relaxed_hand.hands[0].grid_step = "6"
        bpy.ops.ed.undo_push(message="grid")
        before = file_state()
        assert bpy.ops.relaxed_hand.build("EXEC_DEFAULT", True, hand_index=0) == {"FINISHED"}
        assert bpy.data.objects["metarig"].relaxed_hand.hands[0].model_id != ids[0]
        bpy.ops.ed.undo()
        obj = bpy.data.objects["metarig"]
        assert [h.model_id for h in obj.relaxed_hand.hands] == ids
        assert file_state() == before
    built_hands.forget()


# --- files -------------------------------------------------------------------------------------

_OPEN_WITHOUT_EXTENSION = """
import json, sys
import bpy
bpy.ops.wm.open_mainfile(filepath=sys.argv[1])
obj = bpy.data.objects["metarig"]
out = {}
for name in json.loads(sys.argv[2]):
    pb = obj.pose.bones[name]
    q = pb.rotation_quaternion if pb.rotation_mode == "QUATERNION" else pb.rotation_euler.to_quaternion()
    out[name] = list(q)
print("POSE" + json.dumps(out))
"""


def test_file_saved_live_opens_keyed_without_the_extension_and_resumes_with_it(built_file, tmp_path):
    obj = reopen(built_file)
    scene = bpy.context.scene
    scene.frame_set(80)
    keyed = mapped_pose(obj, "right")
    hand = hand_of(obj, "right")
    hand.enabled = True
    scene.frame_set(80)
    relaxed = mapped_pose(obj, "right")
    assert not poses_close(relaxed, keyed, 1e-3)
    path = str(tmp_path / "live.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    assert poses_close(mapped_pose(obj, "right"), relaxed)  # still live after saving
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    done = subprocess.run([sys.executable, "-c", _OPEN_WITHOUT_EXTENSION, path, json.dumps(sorted(keyed))],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "Traceback" not in done.stderr and "Error" not in done.stderr, done.stderr[-2000:]
    bare = json.loads(done.stdout.split("POSE", 1)[1].splitlines()[0])
    assert poses_close(bare, keyed)
    # With the extension: the live mode resumes on load, before any frame change.
    obj = reopen(path)
    assert hand_of(obj, "right").enabled
    assert poses_close(mapped_pose(obj, "right"), relaxed, 1e-4)


def test_four_hands_two_characters_two_scenes_keep_their_own_models(built_file, tmp_path):
    obj = reopen(built_file)
    scene = bpy.context.scene

    def character(name, factor, target_scene):
        new = obj.copy()
        new.data = obj.data.copy()
        new.name = name
        target_scene.collection.objects.link(new)
        return new, factor

    second = bpy.data.scenes.new("Second")
    b, _ = character("metarig.B", 1.15, scene)
    c, _ = character("metarig.C", 0.9, second)
    for rig, factor in ((b, 1.15), (c, 0.9)):
        rig.scale = (factor,) * 3  # a bigger and a smaller character
        for h in rig.relaxed_hand.hands:
            h.model_data = h.model_id = h.model_fingerprint = ""
    bpy.context.view_layer.update()
    second.view_layers[0].update()  # C lives in the other scene: evaluate its transform there
    activate(b)
    assert bpy.ops.relaxed_hand.build(hand_index=-1) == {"FINISHED"}
    c_hands = list(c.relaxed_hand.hands)
    for h in c_hands:
        built_hands.forget()
        building.build_now(c, h)
    rigs = (obj, b, c)
    ids = {(r.name, h.side): h.model_id for r in rigs for h in r.relaxed_hand.hands}
    assert len(set(ids.values())) == 6
    lengths = {r.name: built_hands.built_hand(r, hand_of(r, "right"))[1].geometry.forearm_length for r in rigs}
    assert lengths["metarig.B"] > lengths["metarig"] > lengths["metarig.C"]
    # A model fits its own rig only.
    assert not model_store.fits(hand_of(obj, "right").model_fingerprint, built_hands.built_hand(b, hand_of(b, "right"))[1])[0]
    for r in rigs:
        for h in r.relaxed_hand.hands:
            h.enabled = True
    scene.frame_set(80)
    second.frame_set(80)
    for r in rigs:
        assert all(h.last_error == "" for h in r.relaxed_hand.hands), [h.last_error for h in r.relaxed_hand.hands]
    path = str(tmp_path / "crowd.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    reopen(path)
    assert {(r, h.side): h.model_id for r in ("metarig", "metarig.B", "metarig.C")
            for h in bpy.data.objects[r].relaxed_hand.hands} == ids
    assert len(bpy.data.scenes) == 2


# --- physics -----------------------------------------------------------------------------------


def _sphere(n):
    """n orientations spread evenly over the sphere of forearm directions (Fibonacci)."""
    k = np.arange(n) + 0.5
    return np.arcsin(1 - 2 * k / n), np.remainder(k * math.pi * (3 - math.sqrt(5)), 2 * math.pi) - math.pi


def test_lookup_over_2000_orientations_is_finite_and_inside_the_ranges(built_file):
    obj = reopen(built_file)
    for h in obj.relaxed_hand.hands:
        km = built_hands.built_hand(obj, h)[0]
        q = km.lookup_many(*_sphere(2000))
        lo, hi = np.asarray(km.hand.ranges).T
        assert np.all(np.isfinite(q))
        assert np.degrees(max(np.max(lo - q), np.max(q - hi))) <= 0.5


def test_simulation_through_2000_orientations_with_20_rad_s_spins_and_sudden_stops(right_hand):
    """One continuous run: a spiral that passes 2000 orientations over the whole sphere, then
    spins at 20 rad/s about three axes, each ending in a dead stop."""
    from relaxed_hand_addon.core.physics.dynamics import run_driven
    from relaxed_hand_addon.core.rotations import matrix_to_quat

    rate = 240.0
    t_spiral = 24.0
    n = int(t_spiral * rate)
    s = np.linspace(0.0, 1.0, n)
    inc = np.arcsin(np.clip(2 * s - 1, -1, 1)) * 0.999
    rot = np.remainder(40 * math.pi * s + math.pi, 2 * math.pi) - math.pi
    R = [core.forearm_rotation(inc, rot)]
    start = R[0][-1]
    for axis in (0, 1, 2):
        spin, hold = int(0.5 * rate), int(0.5 * rate)
        ang = np.concatenate([20.0 * np.arange(1, spin + 1) / rate, np.full(hold, 20.0 * spin / rate)])
        c, si = np.cos(ang), np.sin(ang)
        A = np.zeros((len(ang), 3, 3))
        i, j = [(1, 2), (2, 0), (0, 1)][axis]
        A[:, axis, axis] = 1
        A[:, i, i] = A[:, j, j] = c
        A[:, i, j], A[:, j, i] = -si, si
        R.append(np.einsum("nij,jk->nik", A, start))
        start = R[-1][-1]
    R = np.concatenate(R)
    t = np.arange(len(R)) / rate
    pos = right_hand.geometry.forearm_length * R[:, :, 0]
    visited = core.orientation(R[:n])
    assert len(visited[0]) >= 2000 and np.ptp(visited[0]) > math.radians(170)
    q, _ = run_driven(right_hand, t, pos, matrix_to_quat(R))  # raises on any MuJoCo warning
    lo, hi = np.asarray(right_hand.ranges).T
    assert np.all(np.isfinite(q))
    assert np.degrees(max(np.max(lo - q), np.max(q - hi))) <= 0.5


def test_dynamic_bake_of_a_20_rad_s_swing_with_a_dead_stop(built_file):
    obj = reopen(built_file)
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 60, 1.0  # the sharpest stop a bake sees: one 60 fps frame
    fps = 60.0
    action = bpy.data.actions.new("fast swing")
    obj.animation_data.action = action
    pb = obj.pose.bones["upper_arm.R"]
    pb.rotation_mode = "XYZ"
    frames = np.arange(1, 61)
    angle = np.minimum(frames - 1, 30) * 20.0 / fps  # 20 rad/s for half a second, then a dead stop
    for axis in range(3):
        fc = anim_compat.new_fcurve(obj, action, 'pose.bones["upper_arm.R"].rotation_euler', axis, "upper_arm.R")
        values = angle if axis == 0 else np.zeros_like(angle)
        anim_compat.write_keys(fc, frames.astype(np.float32), values)
        for k in fc.keyframe_points:
            k.interpolation = "LINEAR"
    assert bpy.ops.relaxed_hand.bake(mode="dynamic", hands="right", use_scene_range=False, frame_start=1,
                                     frame_end=60) == {"FINISHED"}
    hand = hand_of(obj, "right")
    km, rig_hand, _ = built_hands.built_hand(obj, hand)
    lo, hi = np.asarray(km.hand.ranges).T
    worst = 0.0
    for f in frames:
        scene.frame_set(int(f))
        a = armature.bone_angles(obj.evaluated_get(bpy.context.evaluated_depsgraph_get()), rig_hand)
        assert np.all(np.isfinite(a))
        present = ~np.isnan(a) if np.ndim(a) else True
        worst = max(worst, float(np.max(np.where(present, np.maximum(lo - a, a - hi), 0.0))))
    assert math.degrees(worst) <= 0.5
