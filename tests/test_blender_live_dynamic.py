"""The live dynamic preview: the real frame handler through playback, jumps, edits, file loads
and renders, against the dynamic bake of the same frames."""

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import reopen, tiny_cycles  # noqa: E402

from relaxed_hand_addon import api  # noqa: E402
from relaxed_hand_addon.blender.bake import baking
from relaxed_hand_addon.blender.common import built_hands
from relaxed_hand_addon.blender.live import dynamic

from relaxed_hand_addon.blender.live import simulation_cache  # noqa: E402
from relaxed_hand_addon.blender.common.anim_compat import action_fcurves  # noqa: E402
from relaxed_hand_addon.blender.common.hand_props import mapping_from_props  # noqa: E402

pytestmark = pytest.mark.blender
END = 200  # the sample's flick (frames 135-150) and its settling included


def right_hand(obj):
    return next(h for h in obj.relaxed_hand.hands if h.side == "right")


def dynamic_scene(built_file):
    obj = reopen(built_file)
    scene = bpy.context.scene
    scene.frame_end = END
    hand = right_hand(obj)
    scene.frame_set(scene.frame_start)
    assert api.live(obj, "right", True, mode="dynamic") == ["right"] and hand.live_mode == "DYNAMIC"
    return obj, scene, hand


def hand_pose(obj, hand):
    """The mapped bones' local rotations as shown now."""
    names = mapping_from_props(hand).bones()[1:]
    return {n: obj.pose.bones[n].rotation_quaternion.copy() for n in names}


def angle_deg(a, b):
    return max(math.degrees(a[n].rotation_difference(b[n]).angle) for n in a)


def baked_pose(obj, action, names, frame):
    from mathutils import Quaternion

    curves = {}
    for fc in action_fcurves(action):
        if fc.data_path.endswith("rotation_quaternion"):
            curves.setdefault(fc.data_path.split('"')[1], {})[fc.array_index] = fc
    return {n: Quaternion([curves[n][i].evaluate(frame) for i in range(4)]) for n in names}


def test_played_from_the_first_frame_it_is_the_dynamic_bake(built_file):
    obj, scene, hand = dynamic_scene(built_file)
    shown = {}
    for f in range(scene.frame_start, END + 1):
        scene.frame_set(f)
        shown[f] = hand_pose(obj, hand)
    cache = simulation_cache.existing(obj, hand)
    assert cache.ranges() == [(1, END)] and cache.complete(1, END)
    # An independent dynamic bake (the cache forgotten first, so it simulates on its own).
    api.live(obj, "right", False)
    simulation_cache.clear()
    report = api.bake(obj, "right", "dynamic").bake
    assert report["from_live_cache"] == [] and report["subframe_frames"]["right"] > 0
    action = obj.animation_data.action
    worst = {f: angle_deg(shown[f], baked_pose(obj, action, shown[f], f)) for f in shown}
    assert max(worst.values()) < 2.0, max(worst.items(), key=lambda kv: kv[1])
    assert max(worst[f] for f in range(180, END + 1)) < 0.5  # the arm holds still at the end
    # With the preview played through, the bake writes the cache as it is.
    api.restore(obj)
    api.live(obj, "right", True)
    for f in range(scene.frame_start, END + 1):
        scene.frame_set(f)
    api.live(obj, "right", False)
    report = api.bake(obj, "right", "dynamic").bake
    assert report["from_live_cache"] == ["right"]
    action = obj.animation_data.action
    assert max(angle_deg(shown[f], baked_pose(obj, action, shown[f], f)) for f in (60, 140, 150)) < 0.01


def test_jumps_show_cached_frames_resimulate_near_ones_and_restart_far_ones(built_file):
    obj, scene, hand = dynamic_scene(built_file)
    shown = {}
    for f in range(1, 41):
        scene.frame_set(f)
        shown[f] = hand_pose(obj, hand)
    cache = simulation_cache.existing(obj, hand)
    played = {f: cache.states[f].q.copy() for f in (20, 40)}
    # Played on, the next frames were read from the F-curves and simulated ahead (the last run
    # in the background: waited for here).
    simulation_cache.collect(cache)
    K = max(cache.states)
    assert 40 < K <= 40 + cache.ahead_margin + simulation_cache.AHEAD_FRAMES and set(range(1, K + 1)) == set(cache.states)
    # Back to a cached frame: shown at once, nothing simulated again.
    before = dict(cache.states)
    scene.frame_set(20)
    assert cache.states.keys() == before.keys() and cache.states[20] is before[20]
    assert angle_deg(hand_pose(obj, hand), shown[20]) < 1e-4
    # A jump a little ahead resimulates the frames between: the same as playing them.
    target = K + 21
    scene.frame_set(target)
    assert set(range(K + 1, target + 1)) <= set(cache.states) and f"Simulated frames {K + 1}-{target - 1}" in cache.note
    reference = cache.states[target].q.copy()
    simulation_cache.clear()
    for f in range(1, target + 1):
        scene.frame_set(f)
    assert np.allclose(simulation_cache.existing(obj, hand).states[target].q, reference, atol=1e-9)
    np.testing.assert_allclose(simulation_cache.existing(obj, hand).states[40].q, played[40], atol=1e-9)
    # A jump far ahead restarts from the relaxed pose there, and says so.
    cache = simulation_cache.existing(obj, hand)
    far = max(cache.states) + simulation_cache.NEAR_FRAMES + 30
    scene.frame_set(far)
    assert not cache.complete(1, far)


def test_edits_invalidate_from_the_first_frame_they_reach_and_loading_clears(built_file, tmp_path):
    obj, scene, hand = dynamic_scene(built_file)
    for f in range(1, 61):
        scene.frame_set(f)
    cache = simulation_cache.existing(obj, hand)
    last = max(cache.states)  # 60 and the frames read ahead from it
    assert cache.ranges() == [(1, last)] and last >= 60
    fc = next(f for f in action_fcurves(obj.animation_data.action) if 'forearm.R"].rotation' in f.data_path)
    frames = [k.co[0] for k in fc.keyframe_points]
    i = next(j for j, fr in enumerate(frames) if fr > last)  # a key after the cached range
    far = fc.keyframe_points[min(i + 3, len(frames) - 1)]
    far.co[1] += 0.1
    far.handle_left[1] += 0.1
    far.handle_right[1] += 0.1
    fc.update()
    bpy.context.view_layer.update()
    assert cache.ranges() == [(1, last)]  # it cannot reach the cached frames
    kp = fc.keyframe_points[3]
    kp.co[1] += 0.1
    kp.handle_left[1] += 0.1
    kp.handle_right[1] += 0.1
    fc.update()
    bpy.context.view_layer.update()
    first = int(frames[1])
    assert cache.ranges() == [(1, first - 1)] and f"cleared from frame {first}" in cache.note
    # A constraint on the arm can change every frame.
    con = obj.pose.bones["forearm.R"].constraints.new("COPY_ROTATION")
    con.influence = 0.0
    bpy.context.view_layer.update()
    assert cache.states == {}
    obj.pose.bones["forearm.R"].constraints.remove(con)
    # A frame whose forearm reads otherwise than it was simulated with is simulated again.
    scene.frame_set(1)
    scene.frame_set(2)
    cache = simulation_cache.existing(obj, hand)
    cache.poses[2] = (cache.poses[2][0] + 0.01, cache.poses[2][1])
    scene.frame_set(2)
    assert "moves otherwise at frame 2" in cache.note
    # Saved files hold no cache, and opening a file empties it.
    for f in range(3, 31):
        scene.frame_set(f)
    old = simulation_cache.existing(obj, hand)
    path = tmp_path / "with_cache.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path), copy=True)
    obj = reopen(path)
    new = simulation_cache.existing(obj, right_hand(obj))
    assert new is not old and (new is None or max(new.states) < bpy.context.scene.frame_current + simulation_cache.READ_AHEAD_FRAMES)


def test_clear_cache_operator_and_mode_switch(built_file):
    obj, scene, hand = dynamic_scene(built_file)
    for f in range(1, 11):
        scene.frame_set(f)
    index = list(obj.relaxed_hand.hands).index(hand)
    assert bpy.ops.relaxed_hand.clear_cache(hand_index=index) == {"FINISHED"}
    cache = simulation_cache.existing(obj, hand)
    # Shown again: frame 10 simulated from the scene's start, and the frames after it read ahead.
    assert cache.states and 10 <= max(cache.states) < 10 + simulation_cache.READ_AHEAD_FRAMES
    assert "from the scene's start" in cache.note
    hand.live_mode = "KINEMATIC"
    assert simulation_cache.existing(obj, hand) is None
    scene.frame_set(12)
    km = built_hands.built_hand(obj, hand)[0]
    assert km is not None and simulation_cache.existing(obj, hand) is None  # the lookup, no simulation


def test_a_render_of_one_frame_simulates_its_lead_in_and_renders_the_bake(built_file, tmp_path):
    obj, scene, hand = dynamic_scene(built_file)
    r = tiny_cycles(scene, 96, 54)
    simulation_cache.clear()
    scene.frame_current = 144  # no frame change in the viewport: the render alone poses the hand
    r.filepath = str(tmp_path / "live.png")
    assert bpy.ops.render.render(write_still=True) == {"FINISHED"}
    cache = simulation_cache.existing(obj, hand)
    assert cache.complete(1, 144) and "from the scene's start" in cache.note
    live_image = _pixels(tmp_path / "live.png")
    # In order, as an animation render goes: frames 143-144 from that same lead-in.
    scene.frame_start, scene.frame_end = 1, END
    api.live(obj, "right", False)
    simulation_cache.clear()
    api.bake(obj, "right", "dynamic")
    scene.frame_set(144)
    r.filepath = str(tmp_path / "baked.png")
    bpy.ops.render.render(write_still=True)
    baked_image = _pixels(tmp_path / "baked.png")
    assert np.abs(live_image - baked_image).max() < 0.02


def _pixels(path):
    img = bpy.data.images.load(str(path))
    try:
        return np.array(img.pixels[:]).reshape(img.size[1], img.size[0], -1)[..., :3]
    finally:
        bpy.data.images.remove(img)


def test_panel_draws_with_property_split_and_every_property_has_a_tooltip(built_file):
    from relaxed_hand_addon.blender import panel, properties

    obj, scene, hand = dynamic_scene(built_file)
    obj.relaxed_hand.active = list(obj.relaxed_hand.hands).index(hand)  # the panel shows the active hand
    scene.frame_set(2)

    class Layout:
        def __init__(self, log, split=False):
            self.log, self.use_property_split, self.use_property_decorate = log, split, True
            self.active = self.enabled = True

        def __getattr__(self, name):
            def call(*args, **kwargs):
                self.log.append((name, args, kwargs, self.use_property_split))
                # A sub-layout starts with its parent's property split, as in Blender.
                return Layout(self.log, self.use_property_split) if name in ("row", "column", "box", "split") else Op()
            return call

    class Op:
        hand_index = 0

    class Context:
        active_object = obj

    Context.scene = scene
    for cls in (panel.VIEW3D_PT_relaxed_hand, panel.VIEW3D_PT_relaxed_hand_live, panel.VIEW3D_PT_relaxed_hand_rest,
                panel.VIEW3D_PT_relaxed_hand_bones, panel.VIEW3D_PT_relaxed_hand_bake, panel.VIEW3D_PT_relaxed_hand_contact):
        log = []
        fake = type("P", (), {"layout": Layout(log)})()
        assert cls.poll(Context) if hasattr(cls, "poll") else True
        cls.draw(fake, Context)
        props = [entry for entry in log if entry[0] == "prop"]
        if props and cls not in (panel.VIEW3D_PT_relaxed_hand_bake, panel.VIEW3D_PT_relaxed_hand_contact):
            assert all(entry[3] for entry in props if entry[1][1] not in ("enabled",)), cls.__name__
        if cls is panel.VIEW3D_PT_relaxed_hand_live:
            labels = [entry[2].get("text", "") for entry in log if entry[0] == "label"]
            last = max(simulation_cache.existing(obj, hand).states)  # frame 2 and the frames read ahead from it
            assert last > 2 and any(t.startswith(f"Cached frames 1-{last}") for t in labels), labels
            assert ("operator", ("relaxed_hand.clear_cache",)) in [(e[0], e[1]) for e in log]
    for cls in (properties.RelaxedHandHand, properties.RelaxedHandCollider, properties.RelaxedHandSettings):
        for prop in cls.bl_rna.properties:
            if prop.identifier in ("rna_type", "name") or prop.is_hidden:
                continue
            assert prop.description, f"{cls.__name__}.{prop.identifier} has no tooltip"


def test_without_moving_the_scene_a_fast_frame_is_interpolated(built_file):
    # A UI render's thread may not move the scene: a fast frame is then simulated without
    # sub-frames (interpolated), never an error.
    from relaxed_hand_addon import core

    obj, scene, hand = dynamic_scene(built_file)
    km = built_hands.built_hand(obj, hand)[0]
    cache = simulation_cache.cache_for(obj, hand, km, 24.0)
    cache.invalidate_from(-10**9)
    p = np.zeros(3)
    # 28 degrees in a frame after 2: fast (sub-frames wanted), but under the cut rule's 35
    R = [core.forearm_rotation(math.radians(a), 0.0, 0.0) for a in (-80.0, -78.0, -50.0)]
    cache.record(1, cache.sim.start(cache.time(1), p, R[0]), p, R[0], 1)
    cache.record(2, cache.sim.advance(cache.states[1], cache.time(2), p, R[1]), p, R[1], 1)
    from relaxed_hand_addon.core.pipeline.planning import needs_subframes

    assert needs_subframes((p, R[0]), (p, R[1]), (p, R[2]))
    state, = dynamic._step_frames(cache, 3, [(p, R[2])], None, scene.frame_end)
    assert np.all(np.isfinite(state.q)) and cache.run_start[3] == 1


def test_sub_frames_are_read_from_the_f_curves_where_nothing_else_moves_the_arm(built_file, monkeypatch):
    obj, scene, hand = dynamic_scene(built_file)
    calls = []
    from relaxed_hand_addon.blender.common import scene_reading

    real = scene_reading.evaluated_forearms
    monkeypatch.setattr(scene_reading, "evaluated_forearms", lambda *a: calls.append(a[3]) or real(*a))

    def play():
        simulation_cache.clear()
        for f in range(1, 160):  # through the flick, whose frames are read at sub-frames
            scene.frame_set(f)
        return {f: s.q.copy() for f, s in simulation_cache.existing(obj, hand).states.items()}

    direct = play()
    assert calls == []  # no nested frame changes: the sample's arm is read from its F-curves

    def other_script(scene, depsgraph=None):
        pass

    bpy.app.handlers.frame_change_post.append(other_script)
    try:
        evaluated = play()
    finally:
        bpy.app.handlers.frame_change_post.remove(other_script)
    assert len(calls) > 0 and all(len(frames) == 4 for frames in calls)  # 120 Hz inside a 24 fps frame
    # The evaluated path cannot read ahead (each frame is evaluated as it is reached).
    assert set(range(1, 160)) <= direct.keys() and evaluated.keys() == set(range(1, 160))
    assert max(np.max(np.abs(direct[f] - evaluated[f])) for f in evaluated) < 1e-5


def test_played_on_the_next_frames_are_simulated_in_the_background(built_file, monkeypatch):
    import threading

    obj, scene, hand = dynamic_scene(built_file)
    scene.frame_set(1)
    cache = simulation_cache.existing(obj, hand)
    # A (re)start sets the next READ_AHEAD_FRAMES simulating in a thread of their own at once.
    assert cache.ranges() == [(1, 1)]
    first = list(range(2, 2 + simulation_cache.READ_AHEAD_FRAMES))
    assert cache.ahead is not None and cache.ahead.frames == first
    # Frame 2 is among them: waited for, then shown from the cache; at a simulated frame with
    # fewer than the margin (AHEAD_MARGIN) simulated after it, the next AHEAD_FRAMES run in the
    # background while the animation plays on.
    scene.frame_set(2)
    ahead = list(range(first[-1] + 1, first[-1] + 1 + simulation_cache.AHEAD_FRAMES))
    assert cache.ranges() == [(1, first[-1])] and cache.ahead is not None and cache.ahead.frames == ahead
    simulation_cache.collect(cache)
    assert cache.ahead is None and cache.ranges() == [(1, ahead[-1])]
    # An edit that reaches frames being simulated ahead drops them with the stale cached ones.
    scene.frame_set(ahead[-1] - cache.ahead_margin + 1)
    assert cache.ahead is not None and cache.ahead.frames[0] == ahead[-1] + 1
    fc = next(f for f in action_fcurves(obj.animation_data.action) if 'forearm.R"].rotation' in f.data_path)
    index = next(i for i, k in enumerate(fc.keyframe_points) if k.co[0] > 30)
    key_frame = fc.keyframe_points[index].co[0]

    def nudge(by):  # a key's value and handles (points are fetched again after every update)
        kp = fc.keyframe_points[index]
        kp.co[1] += by
        kp.handle_left[1] += by
        kp.handle_right[1] += by
        fc.update()

    nudge(0.1)
    bpy.context.view_layer.update()
    simulation_cache.collect(cache)
    assert not [f for f in cache.states if f > ahead[-1]] and max(cache.states, default=0) < key_frame
    # What the background gives is what the frame handler simulating every frame itself gives.
    simulation_cache.clear()
    nudge(-0.1)

    def played():
        simulation_cache.clear()
        for f in range(1, 121):
            scene.frame_set(f)
        c = simulation_cache.existing(obj, hand)
        simulation_cache.collect(c)
        return {f: c.states[f].q.copy() for f in range(1, 121)}

    background = played()
    monkeypatch.setattr(dynamic, "_simulate_ahead", lambda *args, **kwargs: None)
    itself = played()
    worst = max(float(np.max(np.abs(background[f] - itself[f]))) for f in itself)
    assert math.degrees(worst) < 1e-9  # runs split otherwise, and each continues the one before exactly
    simulation_cache.clear()
    assert not [t for t in threading.enumerate() if t.name == "relaxed_hand_live_ahead" and t.is_alive()]


def test_the_two_hands_start_their_runs_ahead_on_different_frames(built_file):
    # Both hands dynamic, played on: each run ahead is planned on the main thread (the F-curves
    # read for its frames), and the left hand starts its runs AHEAD_STAGGER frames sooner than
    # the right, so that no frame plans both.
    obj, scene, _ = dynamic_scene(built_file)
    for h in obj.relaxed_hand.hands:
        h.enabled, h.live_mode = True, "DYNAMIC"
    simulation_cache.clear()
    started = {}
    last = {}
    for f in range(1, 121):
        scene.frame_set(f)
        for h in obj.relaxed_hand.hands:
            cache = simulation_cache.existing(obj, h)
            job = cache.ahead if cache is not None else None
            if job is not None and last.get(h.side) is not job:
                started.setdefault(h.side, []).append(f)
                last[h.side] = job
    assert set(started) == {"left", "right"}
    # The first runs start together: a short one at the start (frame 1), the first long one at
    # the next frame; from then on the hands take turns.
    assert started["left"][:2] == started["right"][:2] == [1, 2]
    later = {side: frames[2:] for side, frames in started.items()}
    assert len(later["left"]) >= 2 and len(later["right"]) >= 2
    assert not set(later["left"]) & set(later["right"]), started
    margins = {h.side: simulation_cache.existing(obj, h).ahead_margin for h in obj.relaxed_hand.hands}
    assert margins["left"] - margins["right"] == simulation_cache.AHEAD_STAGGER["left"] > 0


def test_renaming_the_armature_mid_playback_changes_no_pose(built_file):
    """The session's caches are keyed by the armature itself (its session_uid), not its name:
    renamed while its dynamic hand plays, the simulation goes on as if nothing happened."""
    def play(rename_at=None):
        obj, scene, hand = dynamic_scene(built_file)
        shown = {}
        for f in range(scene.frame_start, 130):
            if f == rename_at:
                obj.name = "renamed rig"
            scene.frame_set(f)
            shown[f] = hand_pose(obj, hand)
        cache = simulation_cache.existing(obj, hand)
        return shown, cache.ranges(), cache.note

    plain, plain_ranges, _ = play()
    renamed, renamed_ranges, note = play(rename_at=80)  # past NEAR_FRAMES: a new cache would restart
    # One run from the first frame each time (runs ahead may have reached past the last frame shown).
    assert all(len(r) == 1 and r[0][0] == 1 and r[0][1] >= 129 for r in (plain_ranges, renamed_ranges))
    assert "Started at frame" not in note and "changed" not in note
    assert max(angle_deg(plain[f], renamed[f]) for f in plain) < 1e-6


def test_loading_a_file_clears_the_session_registry(built_file):
    from relaxed_hand_addon.blender.session import SESSION

    obj, scene, hand = dynamic_scene(built_file)
    for f in range(1, 30):
        scene.frame_set(f)
    assert SESSION.models and SESSION.built and SESSION.simulations and SESSION.prepared
    cache = simulation_cache.existing(obj, hand)
    bpy.ops.wm.open_mainfile(filepath=built_file)  # load_post clears it all, runs ahead joined
    assert cache.ahead is None or not cache.ahead.thread.is_alive()
    assert not (SESSION.models or SESSION.built or SESSION.simulations or SESSION.prepared or SESSION.snapshots)
