"""Build samples/gesture.blend procedurally from Blender's own Rigify human metarig.

The scene: the metarig; a simple rigidly skinned mesh on both arms and hands so
that a render shows the hands; a camera and a light; and a ~250-frame, 24 fps
arm gesture on both arms: forearm from hanging to head height and back, palm
turned down, vertical (thumb up) and up along the way, with two fast flicks.

Run with the pip bpy:  python samples/build_gesture.py [OUT.blend]

:func:`build_pointing` makes samples/pointing.blend: the same scene with a keyed pointing left
hand held under tension, released into relaxation while the arm moves, and held again;
:func:`build_table` samples/table.blend: the right hand lowered onto a table it rests on.
"""

import math
import os
import sys

import bpy  # noqa: I001  (bpy first: the pip module sets up bmesh and mathutils)
import bmesh
from mathutils import Matrix, Vector

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

from relaxed_hand_addon.core.forearm import forearm_rotation

FPS = 24
FRAMES = 250
ARM_BONES = ["upper_arm", "forearm", "hand", "thumb.01", "thumb.02", "thumb.03"] + [
    f"{p}.0{i}" for p in ("palm",) for i in range(1, 5)
] + [f"f_{f}.0{i}" for f in ("index", "middle", "ring", "pinky") for i in range(1, 4)]

# Keys of the forearm's orientation: (frame, inclination deg, rotation deg for
# a right hand, heading deg: 0 = forward).  The left arm mirrors the right.
# Rotation 0 = palm down, 90 = thumb up, 180 = palm up (docs/conventions.md).
KEYS = [
    (1, -88, 90, 0),  # hanging at the side, thumb forward
    (30, -60, 60, 0),
    (55, -5, 0, 0),  # forearm forward, horizontal, palm down
    (80, 0, 90, 0),  # palm vertical, thumb up
    (105, 10, 175, 0),  # palm up, a presenting gesture
    (135, 70, 120, 10),  # up to head height, forearm leaning back
    (140, 72, 110, 10),
    (144, 20, 40, 5),  # fast flick down (a beat): ~50 degrees in 4 frames
    (150, 35, 30, 0),
    (175, 5, -10, 0),
    (185, 8, 150, 0),  # fast twist, palm down to palm up in 10 frames
    (200, 0, 170, 0),
    (225, -50, 80, 0),
    (250, -88, 90, 0),  # back to hanging
]


def add_metarig():
    import addon_utils

    addon_utils.enable("rigify", default_set=True)
    bpy.ops.object.armature_human_metarig_add()
    rig = bpy.context.object
    rig.name = "metarig"
    return rig


def bone_mesh(rig):
    """One mesh on both arms: a tapered box per bone, weighted 1.0 to that bone."""
    mesh = bpy.data.meshes.new("arms")
    bm = bmesh.new()
    groups = []
    for side in ("L", "R"):
        for base in ARM_BONES:
            name = f"{base}.{side}"
            bone = rig.data.bones.get(name)
            if bone is None:
                continue
            head, tail = Vector(bone.head_local), Vector(bone.tail_local)
            axis = (tail - head).normalized()
            x = Vector(bone.x_axis).normalized()
            z = axis.cross(x).normalized()
            # (radius at head, radius at tail, width factor along x, thickness factor along z)
            if base.startswith("palm"):
                r0, r1, wx, wz = 0.012, 0.011, 1.0, 1.0
            elif base in ("upper_arm", "forearm"):
                r0, r1, wx, wz = 0.045, 0.035, 1.0, 1.0
            elif base == "hand":
                r0, r1, wx, wz = 0.028, 0.02, 1.0, 1.0
            else:
                r0, r1, wx, wz = 0.0085, 0.0075, 1.0, 1.0
            verts = []
            for t, r in ((0.0, r0), (1.0, r1)):
                c = head + (tail - head) * t
                for sx, sz in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                    verts.append(bm.verts.new(c + x * (sx * r * wx) + z * (sz * r * wz)))
            bm.verts.ensure_lookup_table()
            v = verts
            faces = [(0, 1, 2, 3), (7, 6, 5, 4), (0, 4, 5, 1), (1, 5, 6, 2), (2, 6, 7, 3), (3, 7, 4, 0)]
            for f in faces:
                bm.faces.new([v[i] for i in f])
            bm.verts.index_update()
            groups.append((name, [vv.index for vv in v]))
    bm.verts.index_update()
    bm.to_mesh(mesh)
    bm.free()
    obj = bpy.data.objects.new("arms", mesh)
    bpy.context.scene.collection.objects.link(obj)
    for name, idx in groups:
        vg = obj.vertex_groups.new(name=name)
        vg.add(idx, 1.0, "REPLACE")
    mod = obj.modifiers.new("Armature", "ARMATURE")
    mod.object = rig
    obj.parent = rig
    for poly in mesh.polygons:
        poly.use_smooth = False
    mat = bpy.data.materials.new("skin")
    mat.diffuse_color = (0.8, 0.6, 0.5, 1.0)
    mesh.materials.append(mat)
    return obj


def camera_and_light(scene):
    cam_data = bpy.data.cameras.new("camera")
    cam_data.lens = 32
    cam = bpy.data.objects.new("camera", cam_data)
    scene.collection.objects.link(cam)
    # Three-quarter front view of both hands at chest height.
    cam.location = Vector((1.1, -1.7, 1.55))
    target = Vector((0.0, -0.15, 1.32))
    cam.rotation_euler = (target - cam.location).to_track_quat("-Z", "Y").to_euler()
    scene.camera = cam
    world = bpy.data.worlds.new("world")
    world.color = (0.35, 0.38, 0.42)
    scene.world = world
    light_data = bpy.data.lights.new("sun", "SUN")
    light_data.energy = 3.0
    light = bpy.data.objects.new("sun", light_data)
    light.rotation_euler = (math.radians(40), math.radians(10), math.radians(-30))
    scene.collection.objects.link(light)


def frame_of(R):
    """Columns (distal, lateral, dorsal) -> (distal, dorsal) world vectors."""
    return Vector(R[:, 0]), Vector(R[:, 2])


def align(rest_dir, rest_up, dir_, up):
    """Rotation taking the rest (direction, up) pair onto the target pair."""

    def basis(d, u):
        d = d.normalized()
        u = (u - d * u.dot(d)).normalized()
        return Matrix((d, u, d.cross(u))).transposed()

    return basis(dir_, up) @ basis(rest_dir, rest_up).inverted()


def animate_arm(rig, side):
    mirror = 1.0 if side == "R" else -1.0  # the character faces -Y; its right arm is at -X
    pb_upper = rig.pose.bones[f"upper_arm.{side}"]
    pb_fore = rig.pose.bones[f"forearm.{side}"]
    rest_fore = rig.data.bones[f"forearm.{side}"]
    rest_upper = rig.data.bones[f"upper_arm.{side}"]
    fore_dir0 = Vector(rest_fore.tail_local) - Vector(rest_fore.head_local)
    upper_dir0 = Vector(rest_upper.tail_local) - Vector(rest_upper.head_local)
    # The metarig's rest hand has its palm down: dorsal is world up, less the bone axis.
    dorsal0 = Vector((0, 0, 1))
    for pb in (pb_upper, pb_fore):
        pb.rotation_mode = "QUATERNION"
    # World frame of the paper's angles: heading 0 = the character's forward (-Y).
    to_world = Matrix(((0, 1, 0), (-1, 0, 0), (0, 0, 1)))  # paper x (forward) -> -Y
    for frame, inc, rot, heading in KEYS:
        rot_side = rot if side == "R" else -rot
        R = forearm_rotation(math.radians(inc), math.radians(rot_side), math.radians(mirror * -heading))
        distal, dorsal = frame_of(R)
        distal, dorsal = to_world @ distal, to_world @ dorsal
        # Upper arm: hangs, swings forward a little as the forearm rises.
        lift = max(0.0, inc + 30) / 120.0
        upper_dir = Vector((mirror * -0.15, -0.6 * lift, -1.0 + 0.5 * lift)).normalized()
        upper_up = Vector((0, -1, 0))
        Ru = align(upper_dir0, Vector((0, -1, 0)), upper_dir, upper_up)
        m_upper = Matrix.Translation(rest_upper.head_local) @ Ru.to_4x4() @ Matrix.Translation(-rest_upper.head_local)
        pb_upper.matrix = m_upper @ rest_upper.matrix_local
        bpy.context.view_layer.update()
        elbow = pb_upper.tail.copy()
        Rf = align(fore_dir0, dorsal0, distal, dorsal)
        pb_fore.matrix = Matrix.Translation(elbow) @ Rf.to_4x4() @ rest_fore.matrix_local.to_3x3().to_4x4()
        bpy.context.view_layer.update()
        for pb in (pb_upper, pb_fore):
            pb.keyframe_insert("rotation_quaternion", frame=frame, group=pb.name)


def build(path):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.render.fps = FPS
    scene.frame_start, scene.frame_end = 1, FRAMES
    rig = add_metarig()
    bone_mesh(rig)
    camera_and_light(scene)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="POSE")
    for side in ("L", "R"):
        animate_arm(rig, side)
    bpy.ops.object.mode_set(mode="OBJECT")
    scene.frame_set(1)
    scene.render.resolution_x, scene.render.resolution_y = 480, 270
    bpy.ops.wm.save_as_mainfile(filepath=path, compress=True)
    return path


# The pointing gesture of samples/pointing.blend: the left hand keyed pointing (index straight,
# the other fingers curled, the thumb tucked), held under tension while the arm rises, released
# from frame RELEASE_FRAME over four frames while the arm turns the palm up, held again later.
POINTING_DEG = {"thumb_mcp_flexion": 40.0, "thumb_ip_flexion": 30.0,
                "index_mcp_flexion": 5.0, "index_pip_flexion": 5.0, "index_dip_flexion": 3.0,
                **{f"{f}_{j}_flexion": a for f in ("middle", "ring", "little")
                   for j, a in (("mcp", 70.0), ("pip", 80.0), ("dip", 45.0))}}
RELEASE_FRAME = 96
POINTING_TENSION = ((1, 1.0), (RELEASE_FRAME, 1.0), (RELEASE_FRAME + 4, 0.0), (170, 0.0), (178, 1.0), (250, 1.0))


def key_pointing(rig, side="left"):
    """Key the pointing gesture on one hand of the sample rig: its bones set by the add-on's own
    poser (so the keyed DOF angles are exactly POINTING_DEG; the hand is built for that, at the
    coarsest grid), its tension keyed, its wrist left loose (hold 0)."""
    import numpy as np

    import relaxed_hand_addon
    from relaxed_hand_addon.blender.common import built_hands, pose_writing
    from relaxed_hand_addon.core.hand.dofs import DOF_INDEX

    relaxed_hand_addon.register()
    bpy.context.view_layer.objects.active = rig
    bpy.ops.relaxed_hand.detect()
    hand = next(h for h in rig.relaxed_hand.hands if h.side == side)
    hand.grid_step = "10"
    assert bpy.ops.relaxed_hand.build(hand_index=list(rig.relaxed_hand.hands).index(hand)) == {"FINISHED"}
    _, rig_hand, poser = built_hands.built_hand(rig, hand)
    q = np.array(rig_hand.rest_angles, dtype=float)
    for name, deg in POINTING_DEG.items():
        q[DOF_INDEX[name]] = math.radians(deg)
    scene = bpy.context.scene
    scene.frame_set(1)
    bases = poser.bases(rig, rig.evaluated_get(bpy.context.evaluated_depsgraph_get()), q)
    for name, quat in bases.items():
        if name == rig_hand.mapping.hand:
            continue  # the wrist is left to the tension of the rest of the hand
        pb = rig.pose.bones[name]
        pose_writing.set_basis(pb, quat)
        pb.keyframe_insert(pose_writing.rotation_channels(pb)[0], frame=1, group=name)
    for frame, value in POINTING_TENSION:
        hand.tension = value
        hand.keyframe_insert("tension", frame=frame)
    hand.hold[0] = 0.0  # the wrist hangs loose while the fingers point
    hand.grid_step = "2"  # the default: a build of the sample makes the full model


def build_pointing(path):
    """samples/pointing.blend: the gesture scene with the left hand pointing, held and released."""
    build(path)
    bpy.ops.wm.open_mainfile(filepath=path)
    rig = bpy.data.objects["metarig"]
    key_pointing(rig)
    bpy.context.scene.frame_set(1)
    bpy.ops.wm.save_as_mainfile(filepath=path, compress=True)
    return path


def build_table(path):
    """samples/table.blend: the sample rig's right forearm held palm down and lowered onto a table
    (a scaled cube, the armature's collider) over frames 1-36, its wrist 3 cm over the top from
    then to frame 60: relaxed without contact its fingers go through the top; a dynamic bake rests
    them on it."""
    import numpy as np

    import relaxed_hand_addon
    from relaxed_hand_addon import api
    from relaxed_hand_addon.blender.common import built_hands

    build(path)
    bpy.ops.wm.open_mainfile(filepath=path)
    rig = bpy.data.objects["metarig"]
    relaxed_hand_addon.register()
    bpy.context.view_layer.objects.active = rig
    api.build(rig, "right", grid_step=10)
    hand = next(h for h in rig.relaxed_hand.hands if h.side == "right")
    rig_hand = built_hands.built_hand(rig, hand)[1]
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 60
    action = bpy.data.actions.new("onto the table")
    rig.animation_data.action = action
    scene.frame_set(1)
    name = rig_hand.mapping.forearm
    pb, rest = rig.pose.bones[name], rig.data.bones[name].matrix_local
    world = np.array(rig.matrix_world.to_3x3().normalized())
    R = world.T @ forearm_rotation(0.0, 0.0) @ rig_hand.forearm_frame.T
    M = (Matrix([[float(R[i, j]) for j in range(3)] for i in range(3)]) @ rest.to_3x3().normalized()).to_4x4()
    M.translation = pb.head.copy()
    pb.matrix = M
    bpy.context.view_layer.update()
    pb.keyframe_insert("rotation_quaternion", frame=1, group=name)
    wrist = rig.matrix_world @ rig.pose.bones[rig_hand.mapping.hand].head
    top = wrist.z - 0.03
    for frame, lift in ((1, 0.25), (36, 0.0), (60, 0.0)):
        rig.location.z = lift
        rig.keyframe_insert("location", index=2, frame=frame)
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=(wrist.x, wrist.y - 0.2, top - 0.02))
    table = bpy.context.object
    table.name = "Table"
    table.scale = (0.8, 0.6, 0.04)
    bpy.context.view_layer.objects.active = rig
    api.set_colliders(rig, [table])
    hand.grid_step = "2"  # the default: a build of the sample makes the full model
    scene.frame_set(1)
    bpy.ops.wm.save_as_mainfile(filepath=path, compress=True)
    return path


if __name__ == "__main__":
    args = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else sys.argv[1:]
    out = os.path.abspath(args[0]) if args else os.path.join(HERE, "gesture.blend")
    build(out)
    print(f"wrote {out} ({os.path.getsize(out) // 1024} KiB)")
