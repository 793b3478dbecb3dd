"""Writing the demo's pictures: an RGBA float image saved as PNG by Blender itself (the add-on
draws no plots; the sample tools' plots use matplotlib, which never ships)."""

import numpy as np


def save_png(rgba, path):
    """Write an (H, W, 4) float image (row 0 = bottom, Blender's order) with bpy."""
    import bpy

    h, w, _ = rgba.shape
    img = bpy.data.images.new("relaxed_hand_plot", w, h, alpha=True)
    try:
        img.pixels.foreach_set(np.ascontiguousarray(rgba, dtype=np.float32).ravel())
        img.filepath_raw = str(path)
        img.file_format = "PNG"
        img.save()
    finally:
        bpy.data.images.remove(img)
    return path
