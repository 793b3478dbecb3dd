"""A picture of a kinematic model's grid: heat maps drawn with numpy, saved as PNG by bpy.

No plotting library: three panels (wrist flexion, wrist deviation, index PIP
flexion by default), columns = forearm rotation -180..180, rows = inclination
-90 (bottom) .. 90 (top), each with its own colour range.
"""

import numpy as np

# A perceptually ordered ramp (dark blue -> teal -> yellow), 5 anchors.
_RAMP = np.array(
    [[0.27, 0.00, 0.33], [0.23, 0.32, 0.55], [0.13, 0.57, 0.55], [0.37, 0.79, 0.38], [0.99, 0.91, 0.14]]
)


def colourise(values):
    """(H, W) values -> (H, W, 3) colours on the ramp, scaled to the values' range."""
    v = np.asarray(values, dtype=float)
    lo, hi = np.nanmin(v), np.nanmax(v)
    t = np.zeros_like(v) if hi <= lo else (v - lo) / (hi - lo)
    x = t * (len(_RAMP) - 1)
    i = np.clip(x.astype(int), 0, len(_RAMP) - 2)
    f = (x - i)[..., None]
    return _RAMP[i] * (1 - f) + _RAMP[i + 1] * f


def grid_picture(km, dofs=("wrist_flexion", "wrist_deviation", "index_pip_flexion"), scale=3, gap=12):
    """(H, W, 4) RGBA float image of the chosen DOFs over the grid."""
    from ..core import DOF_NAMES

    panels = []
    for name in dofs:
        a = km.angles[:, :, DOF_NAMES.index(name)]
        rgb = colourise(np.degrees(a))
        rgb = np.repeat(np.repeat(rgb, scale, axis=0), scale, axis=1)
        panels.append(rgb)
    h = panels[0].shape[0]
    spacer = np.ones((h, gap, 3))
    row = [spacer]
    for p in panels:
        row += [p, spacer]
    img = np.concatenate(row, axis=1)
    border = np.ones((gap, img.shape[1], 3))
    img = np.concatenate([border, img, border], axis=0)
    return np.concatenate([img, np.ones(img.shape[:2] + (1,))], axis=2)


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
