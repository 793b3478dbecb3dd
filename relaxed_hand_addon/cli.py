"""The command line: ``python -m relaxed_hand_addon COMMAND ...``.

Commands
--------
demo    Tune and sample the default right and left hands, write their model
        files, a JSON report and a grid picture to ``out/`` (or ``--out``).

Exit status 0 on success; 2 with one line on stderr for bad input.
"""

import argparse
import json
import os
import platform
import sys
import time


class CliError(Exception):
    """A user error: printed as one line on stderr, exit status 2."""


def _demo(args):
    from . import core

    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    report = {"tool": "relaxed_hand demo", "python": platform.python_version(), "hands": {}}
    try:
        import bpy

        report["blender"] = bpy.app.version_string
    except ImportError:
        bpy = None
    for side in ("right", "left"):
        t0 = time.perf_counter()
        hand = core.tune(core.default_hand(side))
        t1 = time.perf_counter()
        km = core.sample(hand)
        t2 = time.perf_counter()
        path = km.save(os.path.join(out, f"default_{side}.rhand"))
        report["hands"][side] = {
            "model_file": path,
            "model_bytes": os.path.getsize(path),
            "grid": list(km.shape),
            "refined_cells": int(len(km.refined_cells)),
            "tune_seconds": round(t1 - t0, 3),
            "sample_seconds": round(t2 - t1, 3),
            "damping_factors_s": hand.damping_factors,
            "relaxation_time_simulated_s": hand.report["relaxation_time_simulated_s"],
            "max_calibration_residual_deg": hand.report["max_calibration_residual_deg"],
            "hand_mass_kg": hand.report["hand_mass_kg"],
        }
        print(f"{side} hand: tuned in {t1 - t0:.2f} s, sampled {km.shape[0]}x{km.shape[1]} in {t2 - t1:.2f} s -> {path}")
        if side == "right" and bpy is not None:
            from .grid_plot import grid_picture, save_png

            png = save_png(grid_picture(km), os.path.join(out, "grid_right.png"))
            report["picture"] = png
            print(f"grid picture -> {png}")
    not_yet = [
        "reading the sample rig (samples/gesture.blend) and driving it live",
        "kinematic and dynamic bakes of its animation and the before/after render",
    ]
    report["not_there_yet"] = not_yet
    path = os.path.join(out, "report.json")
    with open(path, "w") as f:
        json.dump(report, f, indent=2)
    print(f"report -> {path}")
    print("Not there yet: " + "; ".join(not_yet) + ".")
    return 0


def build_parser():
    parser = argparse.ArgumentParser(prog="relaxed_hand", description="Relaxed Hand: passive hands under gravity.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    demo = sub.add_parser("demo", help="build the default hands and write a report to out/")
    demo.add_argument("--out", default="out", help="output folder (default: out)")
    demo.set_defaults(run=_demo)
    return parser




def main(argv=None):
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else argv
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse already printed one usage line
        return 0 if exc.code == 0 else 2
    if not getattr(args, "run", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return args.run(args)
    except CliError as exc:
        print(f"relaxed_hand: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # core errors carry one-sentence messages
        from .core import RelaxedHandError

        if isinstance(exc, RelaxedHandError):
            print(f"relaxed_hand: error: {exc}", file=sys.stderr)
            return 2
        raise
