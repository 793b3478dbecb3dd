"""Rebuild samples/: gesture.blend, pointing.blend, table.blend and the default hand's model file (``make samples`` also
draws docs/relaxed_angles.png and docs/flick_and_twist.gif with the scripts beside this one).

Run with the pip bpy (``make samples``).  The model file is the counterpart of
the sample file the paper published: the default adult hand with the default
(physiological) passive model, calibrated to the paper's Table 1-2, sampled
on the default 2-degree grid.  ``paper_right_format2.rhand`` is not rebuilt:
it is the paper's model as the add-on stored it before the physiological
model (format 2), kept so that a test can check such files still load.
"""

import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import bpy  # noqa: E402,F401  (imported first: the pip module sets up mathutils)

import build_gesture  # noqa: E402

from relaxed_hand_addon import core


def main():
    build_gesture.build(os.path.join(HERE, "gesture.blend"))
    build_gesture.build_pointing(os.path.join(HERE, "pointing.blend"))
    build_gesture.build_table(os.path.join(HERE, "table.blend"))
    # The right hand only: a left hand's model is its mirror (rotation -> -rotation).
    km = core.sample(core.tune(core.default_hand("right")))
    path = km.save(os.path.join(HERE, "default_right.rhand"))
    print(f"wrote {path} ({os.path.getsize(path) // 1024} KiB)")


if __name__ == "__main__":
    main()
