"""The demo's picture (like the paper's Fig. 3, close up): one hand per tile, one row per model.

Rows: the animator's rest pose, the paper's passive model, the physiological
model; columns: frames of the sample where the hand hangs, is palm down, palm
up, and raised palm up.  Each column has its own orthographic camera framed on
the hand (the union of its poses in every row, so the rows compare at one
scale), looking along the hand's side so the fingers' curl shows, world up
kept up so gravity points down in every tile.  Rendered with Cycles on the
CPU at low samples, which works headless with the pip bpy on a machine
without a GPU.
"""

import os
import tempfile

import numpy as np

# Frames of samples/gesture.blend: hanging, palm down, palm up, raised palm up (twice:
# the frames where the paper's kinematic and dynamic bakes disagree).
FRAMES = (1, 55, 105, 126, 136)
TILE_PIXELS = 240
FILL = 0.72  # share of the tile the hand's bones span (the mesh reaches past them)


def _render(scene, path):
    import bpy

    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(path)
    try:
        w, h = img.size
        px = np.empty(w * h * 4, dtype=np.float32)
        img.pixels.foreach_get(px)
        return px.reshape(h, w, 4)
    finally:
        bpy.data.images.remove(img)


def _hand_points(obj, bones):
    """World heads and tails (N,3) of the named bones of the evaluated armature."""
    import bpy

    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    M = np.array(ev.matrix_world)
    pts = []
    for name in bones:
        pb = ev.pose.bones.get(name)
        if pb is None:
            continue
        for p in (pb.head, pb.tail):
            pts.append(M[:3, :3] @ np.array(p) + M[:3, 3])
    return np.array(pts)


def _camera_frame(points, knuckles, towards):
    """(location, rotation matrix (3,3), ortho scale) of a camera looking at ``points`` along
    the knuckle line (the axis the fingers flex about, ``knuckles`` = little to index base),
    from the side that faces ``towards``, world up kept up."""
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    spread = points - centre
    view = knuckles / max(np.linalg.norm(knuckles), 1e-12)
    if np.dot(view, towards - centre) < 0:
        view = -view
    up = np.array([0.0, 0.0, 1.0]) - view * view[2]
    if np.linalg.norm(up) < 1e-6:
        up = np.cross(view, [1.0, 0.0, 0.0])
    up /= np.linalg.norm(up)
    right = np.cross(up, view)
    extent = max(np.ptp(spread @ right), np.ptp(spread @ up))
    R = np.column_stack([right, up, view])  # camera looks down its -Z
    return centre + view * (3.0 * extent + 0.5), R, extent / FILL


def _show(obj, action, bones, scene, frame):
    """``action`` at ``frame``, the hand's bones it does not key at the rig's rest pose (a bone
    no F-curve drives keeps whatever pose it had, here another row's)."""
    from ..blender.common.anim_compat import assign_action

    for name in bones:
        pb = obj.pose.bones.get(name)
        if pb is not None:
            pb.rotation_quaternion = (1.0, 0.0, 0.0, 0.0)
            pb.rotation_euler = (0.0, 0.0, 0.0)
            pb.rotation_axis_angle = (0.0, 0.0, 1.0, 0.0)
    assign_action(obj, action)
    scene.frame_set(frame)


def model_rows_picture(scene, obj, rows, mapping, path, frames=FRAMES, samples=8, log=print):
    """Render ``rows`` [(label, action)] x ``frames`` of the hand ``mapping`` (a HandMapping)
    into one PNG."""
    import bpy
    from mathutils import Matrix

    from ..blender.common.anim_compat import assign_action
    from .images import save_png

    active = obj.animation_data.action
    render = scene.render
    saved = (render.engine, render.resolution_x, render.resolution_y, render.resolution_percentage,
             render.filepath, scene.frame_current, scene.camera)
    cam_data = bpy.data.cameras.new(".relaxed_hand demo")
    cam_data.type = "ORTHO"
    cam = bpy.data.objects.new(".relaxed_hand demo", cam_data)
    scene.collection.objects.link(cam)
    towards = np.array(saved[6].matrix_world.translation) if saved[6] is not None else np.array([0.0, -5.0, 1.5])
    render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    render.resolution_x = render.resolution_y = TILE_PIXELS
    render.resolution_percentage = 100
    scene.camera = cam
    tmp = tempfile.mkdtemp(prefix="relaxed_hand_render_")
    tiles = {}
    try:
        bones = mapping.bones()[1:]
        bases = [mapping.digits[d][0] for d in ("little", "ring", "middle", "index") if mapping.digits.get(d)]
        for f in frames:
            pts = []
            for _, action in rows:
                _show(obj, action, bones, scene, f)
                pts.append(_hand_points(obj, bones))
            base = _hand_points(obj, [bases[0], bases[-1]])
            location, R, scale = _camera_frame(np.concatenate(pts), base[2] - base[0], towards)
            M = Matrix(np.column_stack([np.vstack([R, np.zeros((1, 3))]), np.append(location, 1.0)]).tolist())
            cam.matrix_world = M
            cam_data.ortho_scale = float(scale)
            cam_data.clip_end = float(8.0 * scale + 10.0)
            for label, action in rows:
                _show(obj, action, bones, scene, f)
                tiles[label, f] = _render(scene, os.path.join(tmp, f"{label}_{f}.png"))
            log(f"rendered frame {f}: {', '.join(label for label, _ in rows)}")
    finally:
        assign_action(obj, active)
        (render.engine, render.resolution_x, render.resolution_y, render.resolution_percentage,
         render.filepath, frame, scene.camera) = saved
        bpy.data.objects.remove(cam)
        bpy.data.cameras.remove(cam_data)
        scene.frame_set(frame)
    gap = np.ones((TILE_PIXELS, 4, 4), dtype=np.float32)
    lines = []
    for label, _ in rows:
        row = [tiles[label, frames[0]]]
        for f in frames[1:]:
            row += [gap, tiles[label, f]]
        lines.append(np.concatenate(row, axis=1))
    spacer = np.ones((4, lines[0].shape[1], 4), dtype=np.float32)
    # Blender images start at the bottom row: the first row goes last.
    stack = [lines[-1]]
    for line in reversed(lines[:-1]):
        stack += [spacer, line]
    save_png(np.concatenate(stack, axis=0), path)
    log(f"picture -> {path}")
    return path


def hand_frames(scene, obj, rows, mapping, frames, samples=6, pixels=200, log=print):
    """{(label, frame): (pixels, pixels, 4) RGBA} renders of the hand ``mapping`` at ``frames``
    for each of ``rows`` [(label, action)], by a camera that follows the hand: centred on it at
    every frame (both rows' poses), one view direction (from the scene's camera at the first
    frame, world up kept up) and one scale for the whole run, so the motion reads as motion."""
    import bpy
    from mathutils import Matrix

    from ..blender.common.anim_compat import assign_action

    active = obj.animation_data.action
    render = scene.render
    saved = (render.engine, render.resolution_x, render.resolution_y, render.resolution_percentage,
             render.filepath, scene.frame_current, scene.camera)
    bones = mapping.bones()[1:]
    centres, extents = {}, []
    towards = np.array(saved[6].matrix_world.translation) if saved[6] is not None else np.array([0.0, -5.0, 1.5])
    try:
        for f in frames:
            pts = []
            for _, action in rows:
                _show(obj, action, bones, scene, f)
                pts.append(_hand_points(obj, bones))
            pts = np.concatenate(pts)
            centres[f] = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            extents.append(float(np.max(np.ptp(pts, axis=0))))
        first = centres[frames[0]]
        view = (towards - first) / max(np.linalg.norm(towards - first), 1e-12)
        up = np.array([0.0, 0.0, 1.0]) - view * view[2]
        up /= max(np.linalg.norm(up), 1e-12)
        right = np.cross(up, view)
        R = np.column_stack([right, up, view])
        scale = max(extents) / FILL
        cam_data = bpy.data.cameras.new(".relaxed_hand animation")
        cam_data.type = "ORTHO"
        cam_data.ortho_scale = float(scale)
        cam_data.clip_end = float(8.0 * scale + 10.0)
        cam = bpy.data.objects.new(".relaxed_hand animation", cam_data)
        scene.collection.objects.link(cam)
        render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = samples
        render.resolution_x = render.resolution_y = pixels
        render.resolution_percentage = 100
        scene.camera = cam
        tmp = tempfile.mkdtemp(prefix="relaxed_hand_animation_")
        out = {}
        try:
            for f in frames:
                location = centres[f] + view * (3.0 * max(extents) + 0.5)
                cam.matrix_world = Matrix(np.column_stack([np.vstack([R, np.zeros((1, 3))]),
                                                           np.append(location, 1.0)]).tolist())
                for label, action in rows:
                    _show(obj, action, bones, scene, f)
                    out[label, f] = _render(scene, os.path.join(tmp, f"{len(out)}.png"))
                log(f"rendered frame {f}")
        finally:
            bpy.data.objects.remove(cam)
            bpy.data.cameras.remove(cam_data)
    finally:
        assign_action(obj, active)
        (render.engine, render.resolution_x, render.resolution_y, render.resolution_percentage,
         render.filepath, frame, scene.camera) = saved
        scene.frame_set(frame)
    return out
