"""The demo's before/after picture (like the paper's Fig. 3): rest-pose hands above, relaxed below.

Rendered with Cycles on the CPU at low samples, which works headless with the
pip bpy on a machine without a GPU.
"""

import os
import tempfile

import numpy as np

FRAMES = (55, 80, 105, 144)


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


def before_after(scene, obj, original_action, path, frames=FRAMES, samples=8, log=print):
    """Render ``frames`` with ``original_action`` (before) and the active action (after)."""
    from .anim_compat import assign_action
    from .grid_plot import save_png

    baked = obj.animation_data.action
    render = scene.render
    saved = (render.engine, render.resolution_x, render.resolution_y, render.resolution_percentage,
             render.filepath, scene.frame_current)
    render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    render.resolution_x, render.resolution_y, render.resolution_percentage = 320, 180, 100
    tmp = tempfile.mkdtemp(prefix="relaxed_hand_render_")
    rows = []
    try:
        for label, action in (("before", original_action), ("after", baked)):
            assign_action(obj, action)
            tiles = []
            for f in frames:
                scene.frame_set(f)
                tiles.append(_render(scene, os.path.join(tmp, f"{label}_{f}.png")))
            gap = np.ones((tiles[0].shape[0], 4, 4), dtype=np.float32)
            row = [tiles[0]]
            for t in tiles[1:]:
                row += [gap, t]
            rows.append(np.concatenate(row, axis=1))
            log(f"rendered {label}: frames {', '.join(map(str, frames))}")
    finally:
        assign_action(obj, baked)
        (render.engine, render.resolution_x, render.resolution_y, render.resolution_percentage,
         render.filepath, frame) = saved
        scene.frame_set(frame)
    spacer = np.ones((4, rows[0].shape[1], 4), dtype=np.float32)
    # Blender images start at the bottom row: "after" first puts "before" on top.
    picture = np.concatenate([rows[1], spacer, rows[0]], axis=0)
    save_png(picture, path)
    log(f"picture -> {path}")
    return path
