"""docs/relaxed_angles.png: relaxed angles over the forearm's orientations, the paper's model
beside the physiological one (``make samples``; needs matplotlib, installed by the Makefile for
the sample tools only, never shipped with the add-on).

Each panel is one DOF of the default right hand's kinematic model on its 2-degree grid:
rotation across (-180 to 180 degrees: 0 palm down, 90 thumb up, +-180 palm up), inclination up
(-90 hanging to 90 raised), colour the relaxed angle in degrees.  The paper's model snaps
between two branches in the raised, palm-up band (the index PIP panel shows the edge); the
physiological model has one relaxed pose everywhere.
"""

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import numpy as np  # noqa: E402

from relaxed_hand_addon import core  # noqa: E402

DOFS = (("wrist_flexion", "Wrist flexion"), ("wrist_deviation", "Wrist deviation (ulnar +)"),
        ("index_pip_flexion", "Index PIP flexion"))
MODELS = (("paper", "Paper 2006 (linear springs)"), ("physiological", "Physiological (default)"))


def plot(models, path):
    """Draw the panels of ``models`` [(label, KinematicModel)] into ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(models), len(DOFS), figsize=(4.2 * len(DOFS), 3.4 * len(models)),
                             constrained_layout=True, squeeze=False)
    for row, (label, km) in enumerate(models):
        inc = np.degrees(km.inclinations)  # (rows, columns): the samples' actual orientations
        rot = np.degrees(km.rotations)
        for col, (dof, title) in enumerate(DOFS):
            ax = axes[row, col]
            values = np.degrees(km.angles[:, :, core.DOF_NAMES.index(dof)])
            image = ax.pcolormesh(rot, inc, values, shading="nearest", cmap="viridis")
            ax.set_title(f"{title}\n{label}", fontsize=10)
            ax.set_xlabel("forearm rotation (degrees)")
            ax.set_ylabel("forearm inclination (degrees)")
            ax.set_xticks([-180, -90, 0, 90, 180])
            ax.set_yticks([-90, -45, 0, 45, 90])
            bar = fig.colorbar(image, ax=ax)
            bar.set_label("relaxed angle (degrees)")
    fig.suptitle("Relaxed angles of the default right hand over the forearm's orientations "
                 "(0 = palm down, 90 = thumb up, 180 = palm up)", fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--output", default=os.path.join(os.path.dirname(HERE), "docs", "relaxed_angles.png"))
    parser.add_argument("--grid", type=float, default=2.0, help="grid spacing in degrees")
    args = parser.parse_args()
    hand = core.default_hand("right")
    models = [(label, core.build(hand, passive=passive, rotation_step_deg=args.grid)) for passive, label in MODELS]
    print(f"wrote {plot(models, args.output)}")


if __name__ == "__main__":
    main()
