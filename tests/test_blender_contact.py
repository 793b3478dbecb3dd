"""Contact in Blender: the objects an armature's hands rest on, in kinematic and dynamic bakes
and the live modes; the scripting call, the command line, the report and info."""

import json
import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from blender_helpers import activate, pose_forearm, reopen  # noqa: E402

from relaxed_hand_addon import api, cli  # noqa: E402
from relaxed_hand_addon.blender.common import built_hands  # noqa: E402
from relaxed_hand_addon.blender.common.anim_compat import assign_action  # noqa: E402
from relaxed_hand_addon.core.errors import RelaxedHandError  # noqa: E402

pytestmark = pytest.mark.blender

GAP = 0.03  # the wrist over the table top, m


def right(obj):
    return next(h for h in obj.relaxed_hand.hands if h.side == "right")


def finger_points(obj, hand):
    """(P, 3) world heads and tails of the hand's finger and thumb bones as evaluated now."""
    rig_hand = built_hands.built_hand(obj, hand)[1]
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    names = [n for chain in rig_hand.mapping.digits.values() for n in chain]
    return np.array([list(ev.matrix_world @ ev.pose.bones[n].head) for n in names]
                    + [list(ev.matrix_world @ ev.pose.bones[n].tail) for n in names])


def digit_pose(obj, hand):
    """{bone: armature-space rotation as evaluated now} of the hand's finger and thumb bones."""
    names = [n for chain in built_hands.built_hand(obj, hand)[1].mapping.digits.values() for n in chain]
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    return {n: ev.pose.bones[n].matrix.to_quaternion() for n in names}


def apart(a, b):
    """The most any bone of two :func:`digit_pose` s turns between them, degrees."""
    return max(math.degrees(a[n].rotation_difference(b[n]).angle) for n in a)


def skin_points(obj, hand):
    """(V, 3) world positions, as evaluated now, of the skin's vertices weighted to the hand's
    bones (its palm and digits) by half or more."""
    mapping = built_hands.built_hand(obj, hand)[1].mapping
    names = {mapping.hand, *[b for chain in mapping.digits.values() for b in chain],
             *[c.name for c in obj.data.bones[mapping.hand].children]}
    out = []
    depsgraph = bpy.context.evaluated_depsgraph_get()
    for mesh in bpy.data.objects:
        if mesh.type != "MESH" or not any(m.type == "ARMATURE" and m.object == obj for m in mesh.modifiers):
            continue
        groups = {g.index for g in mesh.vertex_groups if g.name in names}
        chosen = [i for i, v in enumerate(mesh.data.vertices) if any(g.group in groups and g.weight >= 0.5 for g in v.groups)]
        ev = mesh.evaluated_get(depsgraph)
        data = ev.to_mesh()
        out += [list(mesh.matrix_world @ data.vertices[i].co) for i in chosen]
        ev.to_mesh_clear()
    return np.array(out)


def table_scene(built_file, heights):
    """The right forearm palm down, its wrist at ``heights`` (per frame, m) over a table top (a
    scaled cube, its own object) made the armature's collider; returns (obj, table top height)."""
    obj = reopen(built_file)
    scene = bpy.context.scene
    hand = right(obj)
    rig_hand = built_hands.built_hand(obj, hand)[1]
    assign_action(obj, bpy.data.actions.new("onto the table"))
    scene.frame_start, scene.frame_end = 1, len(heights)
    scene.frame_set(1)
    pose_forearm(obj, rig_hand, 0.0, 0.0)
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    wrist = np.array(ev.matrix_world @ ev.pose.bones[rig_hand.mapping.hand].head)
    top = wrist[2] - GAP
    forearm = obj.pose.bones[rig_hand.mapping.forearm]
    for f, h in enumerate(heights, start=1):
        obj.location.z = h - GAP  # the whole rig lowered, the forearm's orientation kept
        obj.keyframe_insert("location", index=2, frame=f)
        forearm.keyframe_insert("rotation_quaternion", frame=f)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(wrist[0], wrist[1], top - 0.02))
    table = bpy.context.object
    table.name = "Table"
    table.scale = (3.0, 3.0, 0.04)
    activate(obj)
    assert api.set_colliders(obj, ["Table"]) == ["Table"]
    return obj, top


@pytest.mark.parametrize("mode", ["kinematic", "dynamic"])
def test_a_bake_rests_the_hand_on_the_table(built_file, mode):
    heights = np.concatenate([np.linspace(0.30, GAP, 30), np.full(18, GAP)])  # lowered at 13 cm/s
    obj, top = table_scene(built_file, heights)
    scene = bpy.context.scene
    hand = right(obj)
    result = api.bake(obj, "right", mode)
    report = result.bake
    assert report["colliders"] == ["Table (auto)"]
    assert report["contact"]["right"]["deepest_mm"] == 0.0 and report["contact"]["right"]["frames_in_contact"] > 10
    assert not result.messages
    lowest = []
    for f in range(1, len(heights) + 1):
        scene.frame_set(f)
        lowest.append(finger_points(obj, hand)[:, 2].min() - top)
    assert min(lowest) >= -1e-4  # no bone through the top at any frame
    assert lowest[0] > 0.05 and lowest[-1] < 0.03  # clear of it at first, resting on it at the end
    # The skin does not sink into the table at rest: the hand's shapes are sized from it (its
    # cage's corners 12 mm from the bones, where the model's capsules are 5-9 mm thick).
    skin = skin_points(obj, hand)
    assert len(skin) > 50 and skin[:, 2].min() - top > -0.5e-3
    api.restore(obj)
    # Without the table the same bake goes through it.
    api.set_colliders(obj, [])
    free = api.bake(obj, "right", mode)
    assert free.bake["colliders"] == [] and free.bake["contact"] == {}
    scene.frame_set(len(heights))
    assert finger_points(obj, hand)[:, 2].min() - top < -0.05
    api.restore(obj)


def test_auto_collides_a_cube_as_a_box_and_a_ball_as_its_hull(built_file):
    from relaxed_hand_addon.blender.common.colliders import collider_tracks

    obj = reopen(built_file)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, -1.0))
    cube = bpy.context.object
    cube.scale = (2.0, 1.0, 0.05)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.1, location=(0.0, 0.0, -2.0))
    activate(obj)
    api.set_colliders(obj, [cube, bpy.data.objects["Sphere"]])
    kinds = {t.collider.name: (t.collider.kind, t.collider.size) for t in collider_tracks(bpy.context.scene, obj, [1])}
    assert kinds["Cube"][0] == "box" and kinds["Cube"][1] == pytest.approx((1.0, 0.5, 0.025))
    assert kinds["Sphere"][0] == "hull"


def test_set_colliders_refuses_cleanly(built_file):
    obj = reopen(built_file)
    with pytest.raises(RelaxedHandError, match="no object 'Nothing'"):
        api.set_colliders(obj, ["Nothing"])
    with pytest.raises(RelaxedHandError, match="its own collider"):
        api.set_colliders(obj, [obj])
    assert len(obj.relaxed_hand.colliders) == 0
    bpy.ops.mesh.primitive_uv_sphere_add(radius=0.1)
    knee = bpy.context.object
    knee.name = "Knee"
    activate(obj)
    assert api.set_colliders(obj, [knee, "Knee"]) == ["Knee"]
    obj.relaxed_hand.colliders[0].shape = "SPHERE"
    assert api.set_colliders(obj, ["Knee"]) == ["Knee"] and obj.relaxed_hand.colliders[0].shape == "SPHERE"
    assert api.set_colliders(obj, []) == [] and len(obj.relaxed_hand.colliders) == 0


def test_the_command_line_bakes_onto_colliders_and_info_lists_them(built_file, tmp_path, capsys):
    heights = np.full(24, GAP)
    obj, _ = table_scene(built_file, heights)
    api.set_colliders(obj, [])
    path = tmp_path / "table.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    out, report = tmp_path / "out.blend", tmp_path / "report.json"
    for mode in ("kinematic", "dynamic"):
        assert cli.main(["bake", str(path), "--mode", mode, "--hands", "right", "--colliders", "Table", "-o", str(out),
                         "--report", str(report)]) == 0
        bake = json.loads(report.read_text())["bakes"][0]
        assert bake["colliders"] == ["Table (auto)"] and bake["contact"]["right"]["deepest_mm"] == 0.0
        assert bake["contact"]["right"]["frames_in_contact"] == len(heights)
    capsys.readouterr()
    assert cli.main(["info", str(out)]) == 0
    assert "colliders: Table (auto)" in capsys.readouterr().out


def test_a_moving_collider_is_followed(built_file):
    """A table raised under a still hand (its own keys): read at every frame, it lifts the fingers."""
    heights = np.full(36, 0.15)
    obj, top = table_scene(built_file, heights)
    table = bpy.data.objects["Table"]
    scene = bpy.context.scene
    start_z = table.location.z
    for f, rise in ((1, 0.0), (24, 0.10), (36, 0.10)):
        table.location.z = start_z + rise
        table.keyframe_insert("location", index=2, frame=f)
    activate(obj)
    bake = api.bake(obj, "right", "dynamic").bake
    assert bake["contact"]["right"]["deepest_mm"] == 0.0 and bake["contact"]["right"]["frames_in_contact"] > 5
    hand = right(obj)
    lowest = []
    for f in (1, 36):
        scene.frame_set(f)
        lowest.append(finger_points(obj, hand)[:, 2].min() - (top + (0.10 if f == 36 else 0.0)))
    assert lowest[0] > 0.0 and -1e-4 <= lowest[1] < 0.03  # clear first, then lifted onto the risen top


def test_the_live_dynamic_preview_rests_on_a_static_collider_as_the_bake_does(built_file):
    heights = np.concatenate([np.linspace(0.30, GAP, 30), np.full(18, GAP)])
    obj, top = table_scene(built_file, heights)
    scene = bpy.context.scene
    hand = right(obj)
    api.bake(obj, "right", "dynamic")
    baked = {}
    for f in range(1, len(heights) + 1):
        scene.frame_set(f)
        baked[f] = digit_pose(obj, hand)
    api.restore(obj)
    assert api.live(obj, "right", True, mode="dynamic") == ["right"]
    worst, lowest = 0.0, []
    for f in range(1, len(heights) + 1):
        scene.frame_set(f)
        worst = max(worst, apart(digit_pose(obj, hand), baked[f]))
        lowest.append(finger_points(obj, hand)[:, 2].min() - top)
    assert worst < 1e-3 and min(lowest) >= -1e-4
    # Moving the (static) table makes a new cache: the frames simulated on it are stale.
    from relaxed_hand_addon.blender.live import simulation_cache

    old = simulation_cache.existing(obj, hand)
    bpy.data.objects["Table"].location.z -= 0.05
    bpy.context.view_layer.update()
    scene.frame_set(2)
    assert simulation_cache.existing(obj, hand) is not old


def test_the_live_kinematic_preview_rests_on_the_table_as_the_bake_does(built_file):
    heights = np.concatenate([np.full(6, 0.40), np.linspace(0.40, GAP, 40), np.full(18, GAP)])
    obj, top = table_scene(built_file, heights)
    scene = bpy.context.scene
    hand = right(obj)

    def pose():
        return digit_pose(obj, hand)

    api.bake(obj, "right", "kinematic")
    baked = {}
    for f in range(1, len(heights) + 1):
        scene.frame_set(f)
        baked[f] = pose()
    api.restore(obj)
    assert api.live(obj, "right", True, mode="kinematic") == ["right"]
    from relaxed_hand_addon.blender.live import resting

    # Jumped to straight away, a frame on the table is reached by resting the frames before it.
    scene.frame_set(len(heights) - 3)
    assert apart(pose(), baked[len(heights) - 3]) < 1e-3
    assert "to reach frame" in resting.note(obj, hand)
    worst, lowest = 0.0, []
    for f in range(1, len(heights) + 1):
        scene.frame_set(f)
        worst = max(worst, apart(pose(), baked[f]))
        lowest.append(finger_points(obj, hand)[:, 2].min() - top)
    assert worst < 1e-3 and min(lowest) >= -1e-4 and lowest[-1] < 0.03
    # Moving the table makes a new rest: the frames rested on it are stale, the hand hangs lower.
    bpy.data.objects["Table"].location.z -= 0.05
    bpy.context.view_layer.update()
    scene.frame_set(len(heights))
    assert apart(pose(), baked[len(heights)]) > 1.0
    assert finger_points(obj, hand)[:, 2].min() - (top - 0.05) >= -1e-4


@pytest.mark.parametrize("mode", ["kinematic", "dynamic"])
def test_the_live_preview_follows_a_moving_collider_as_the_bake_does(built_file, mode):
    """A table raised under a still hand by its own keys: the live hand, played and jumped to,
    rests on it at every frame as the bake does."""
    heights = np.full(40, 0.12)
    obj, top = table_scene(built_file, heights)
    table = bpy.data.objects["Table"]
    scene = bpy.context.scene
    start_z = table.location.z
    for f, rise in ((1, 0.0), (10, 0.0), (30, 0.08), (40, 0.08)):
        table.location.z = start_z + rise
        table.keyframe_insert("location", index=2, frame=f)
    hand = right(obj)

    def pose():
        return digit_pose(obj, hand)

    api.bake(obj, "right", mode)
    baked = {}
    for f in range(1, len(heights) + 1):
        scene.frame_set(f)
        baked[f] = pose()
    api.restore(obj)
    assert apart(baked[1], baked[40]) > 5.0  # the risen table lifts the fingers
    scene.frame_set(1)
    api.live(obj, "right", True, mode=mode)
    scene.frame_set(35)  # jumped to: the frames before solved first, the table read at each
    assert apart(pose(), baked[35]) < 1e-3
    if mode == "kinematic":
        from relaxed_hand_addon.blender.live import resting

        said = resting.note(obj, hand)
        assert "to reach frame 35" in said
        for f in range(36, 41):  # played on: each from the one before (the walk back moved the
            scene.frame_set(f)   # scene, which is no edit: nothing rested is dropped)
        assert resting.note(obj, hand) == said
    worst = 0.0
    for f in range(1, len(heights) + 1):
        scene.frame_set(f)
        worst = max(worst, apart(pose(), baked[f]))
    assert worst < 1e-3
    if mode == "kinematic":
        # An edit of the table's keys drops what was rested on it.
        from relaxed_hand_addon.blender.live import resting
        from relaxed_hand_addon.blender.session import SESSION, hand_key

        from relaxed_hand_addon.blender.common.anim_compat import action_fcurves

        assert SESSION.rests[hand_key(obj, hand.side)].frames
        action_fcurves(table.animation_data.action)[0].keyframe_points[-1].co.y += 0.01
        resting.check(scene)
        assert not SESSION.rests[hand_key(obj, hand.side)].frames


def test_a_wrist_put_inside_a_collider_is_said_once(built_file, capsys):
    """The animator's forearm puts the wrist inside the table over some frames: the bake and the
    live preview say so, in one sentence naming the frames and the collider, and pose the hand
    without a NaN."""
    heights = np.concatenate([np.full(10, GAP), np.full(10, -0.02), np.full(10, GAP)])
    obj, top = table_scene(built_file, heights)
    result = api.bake(obj, "right", "dynamic")
    assert result.bake["contact"]["right"]["wrist_inside"] == [{"collider": "Table", "frames": [11, 20]}]
    assert any("puts the wrist inside 'Table' over frames 11-20" in m for m in result.messages)
    scene = bpy.context.scene
    for f in range(1, 31):
        scene.frame_set(f)
        assert np.all(np.isfinite(finger_points(obj, right(obj))))
    api.restore(obj)
    api.live(obj, "right", True, mode="dynamic")
    from relaxed_hand_addon.blender.live import resting, simulation_cache

    for f in range(1, 16):
        scene.frame_set(f)
    assert "puts the wrist inside 'Table' at frame 11" in simulation_cache.existing(obj, right(obj)).note
    # The live kinematic hand says it too, and poses the hand without a NaN.
    api.live(obj, "right", True, mode="kinematic")
    for f in range(1, 31):
        scene.frame_set(f)
        assert np.all(np.isfinite(finger_points(obj, right(obj))))
    assert "puts the wrist inside 'Table' at frame 15" in resting.note(obj, right(obj))  # the first it showed


def test_body_colliders_are_capsules_on_the_characters_bones(built_file):
    obj = reopen(built_file)
    made = api.add_body_colliders(obj)
    parts = {bpy.data.objects[n].parent_bone for n in made}
    assert {"thigh.L", "thigh.R", "upper_arm.L", "forearm.L", "upper_arm.R", "forearm.R"} <= parts
    for name in made:
        col = bpy.data.objects[name]
        assert col.parent == obj and col.parent_type == "BONE" and col.hide_render and col.type == "MESH"
    assert api.add_body_colliders(obj) == []  # a part that has one keeps it
    # A hand never rests on its own arm: the right hand's colliders leave out the right arm's.
    from relaxed_hand_addon.blender.common.colliders import collider_tracks

    own = {c.collider.name for c in collider_tracks(bpy.context.scene, obj, [1], right(obj))}
    assert not any(n.endswith(("forearm.R", "upper_arm.R")) for n in own) and any(n.endswith("forearm.L") for n in own)
    bake = api.bake(obj, "both", "dynamic", frames=(1, 60)).bake
    assert set(bake["contact"]) == {"left", "right"}
    assert all(np.isfinite(v["deepest_mm"]) for v in bake["contact"].values())
