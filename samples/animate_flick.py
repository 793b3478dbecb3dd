"""docs/flick_and_twist.gif: the sample's fast flick and twist, the kinematic bake beside the
dynamic one (``make samples``; matplotlib and Pillow are the sample tools', never shipped).

The sample scene's hands are built with the default settings and baked both ways; the right
hand is rendered with Cycles on the CPU through frames 132-205 (the arm raised, flicked down
in four frames, then twisted palm down to palm up in ten) by a camera that follows it, and the
two renders of each frame are put side by side, labelled, at the scene's 24 frames a second.
"""

import argparse
import os
import shutil
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import bpy  # noqa: E402  (imported first: the pip module sets up mathutils)
import numpy as np  # noqa: E402

FRAMES = range(132, 206)
PIXELS = 200


def render_rows(frames=FRAMES, pixels=PIXELS, samples=6):
    """{(label, frame): RGBA} of the right hand, kinematic and dynamic bakes of the sample."""
    return render_bakes("gesture.blend", "right", [("Kinematic: the relaxed pose of each frame", "kinematic"),
                                                   ("Dynamic: simulated, it swings and settles", "dynamic")],
                        frames, pixels, samples)


def render_bakes(sample, side, modes, frames, pixels=PIXELS, samples=6):
    """(rows, {(label, frame): RGBA}): one hand of a scene in samples/ (``sample``, a file name),
    built with the default settings and baked in each of ``modes`` ((label, mode) pairs), rendered
    with Cycles on the CPU by a camera that follows it."""
    import relaxed_hand_addon
    from relaxed_hand_addon import api
    from relaxed_hand_addon.blender.common.hand_props import mapping_from_props
    from relaxed_hand_addon.demo.render import hand_frames

    relaxed_hand_addon.register()
    tmp = tempfile.mkdtemp(prefix="relaxed_hand_frames_")
    path = os.path.join(tmp, sample)
    shutil.copy(os.path.join(HERE, sample), path)
    bpy.ops.wm.open_mainfile(filepath=path)
    obj = bpy.data.objects["metarig"]
    api.build(obj)
    rows = []
    for label, mode in modes:
        api.bake(obj, side, mode)
        action = obj.animation_data.action
        action.use_fake_user = True
        action.name = f"relaxed {mode}"
        api.restore(obj)
        rows.append((label, action))
    hand = next(h for h in obj.relaxed_hand.hands if h.side == side)
    return rows, hand_frames(bpy.context.scene, obj, rows, mapping_from_props(hand), list(frames), samples, pixels)


def compose(rows, tiles, frames, path, fps=24.0, title="the sample's flick and twist"):
    """Each frame's renders side by side under their labels, into an animated GIF at ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    images = []
    for f in frames:
        fig, axes = plt.subplots(1, len(rows), figsize=(3.3 * len(rows), 3.6), dpi=80)
        for ax, (label, _) in zip(axes, rows):
            rgba = np.clip(tiles[label, f][::-1], 0.0, 1.0)  # Blender's rows start at the bottom
            ax.imshow(rgba[..., :3] * rgba[..., 3:] + (1.0 - rgba[..., 3:]))
            ax.set_title(label.replace(": ", ":\n"), fontsize=9)
            ax.axis("off")
        fig.suptitle(f"Relaxed Hand: {title}, frame {f}", fontsize=9)
        fig.canvas.draw()
        images.append(Image.fromarray(np.asarray(fig.canvas.buffer_rgba())[..., :3]))
        plt.close(fig)
    palette = images[0].quantize(colors=128)
    frames_q = [im.quantize(palette=palette) for im in images]
    frames_q[0].save(path, save_all=True, append_images=frames_q[1:], duration=int(round(1000.0 / fps)), loop=0,
                     optimize=True)
    return path


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--output", default=os.path.join(os.path.dirname(HERE), "docs", "flick_and_twist.gif"))
    parser.add_argument("--frames", default=f"{FRAMES.start}:{FRAMES.stop - 1}", help="first:last")
    args = parser.parse_args()
    first, last = (int(v) for v in args.frames.split(":"))
    frames = list(range(first, last + 1))
    rows, tiles = render_rows(frames)
    print(f"wrote {compose(rows, tiles, frames, args.output)}")


if __name__ == "__main__":
    main()
