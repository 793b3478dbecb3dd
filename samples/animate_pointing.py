"""docs/pointing_release.gif: samples/pointing.blend's left hand pointing under tension, released
into relaxation while the arm turns the palm up (frames 84-140), the kinematic bake beside the
dynamic one (``make samples``; matplotlib and Pillow are the sample tools', never shipped).
"""

import argparse
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)

import animate_flick  # noqa: E402  (imports bpy first)

FRAMES = range(84, 141)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--output", default=os.path.join(os.path.dirname(HERE), "docs", "pointing_release.gif"))
    args = parser.parse_args()
    frames = list(FRAMES)
    rows, tiles = animate_flick.render_bakes(
        "pointing.blend", "left", [("Kinematic: held, then relaxed at once", "kinematic"),
                                   ("Dynamic: held, then it falls and settles", "dynamic")], frames)
    title = "a pointing hand under tension, released at frame 96"
    print(f"wrote {animate_flick.compose(rows, tiles, frames, args.output, title=title)}")


if __name__ == "__main__":
    main()
