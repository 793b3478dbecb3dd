"""The command line, one code path behind all three entry points.

    python -m relaxed_hand_addon COMMAND ...           (the pip bpy module)
    blender -b -c relaxed_hand COMMAND ...             (bpy.utils.register_cli_command)
    blender -b IN.blend --python-expr "import relaxed_hand_addon.cli as c; c.main(['bake', ...])"

Commands
--------
bake IN.blend -o OUT.blend [--armature NAME] [--hands left,right] [--mode kinematic|dynamic]
     [--frames A:B] [--preroll S] [--passive physiological|paper] [--report R.json]
     Build the hands that have no (fitting) stored model, bake, write OUT atomically.
     IN is never modified.
info IN.blend   Armatures, detected hands and their mapping, stored models.
demo [--out DIR]  The sample scene end to end: build, bake both modes, save, report, picture.

Exit status 0 on success; 2 with one line on stderr for any bad input; 1 when OUT was
written but a hand could not be built (one line on stderr per such hand; the others baked).
"""

import argparse
import json
import os
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class CliError(Exception):
    """A user error: printed as one line on stderr, exit status 2."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise CliError(message)


def build_parser():
    parser = _Parser(prog="relaxed_hand", description="Relaxed Hand: passive hands under gravity.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    bake = sub.add_parser("bake", help="bake relaxed hands into a copy of a .blend")
    bake.add_argument("input", metavar="IN.blend")
    bake.add_argument("-o", "--output", required=True, metavar="OUT.blend")
    bake.add_argument("--armature", help="the armature object to bake (default: every one with hands)")
    bake.add_argument("--hands", default="left,right", help="left, right or left,right (default)")
    bake.add_argument("--mode", default="kinematic", help="kinematic (default) or dynamic")
    bake.add_argument("--frames", help="A:B, inclusive (default: the scene's range)")
    bake.add_argument("--preroll", type=float, default=0.0, help="seconds holding the first pose (dynamic)")
    bake.add_argument("--passive", choices=("physiological", "paper"),
                      help="the passive joint model; a stored model of the other one is rebuilt "
                           "(default: each hand's own setting, and stored models as they are)")
    bake.add_argument("--report", metavar="R.json", help="write a JSON report")
    bake.set_defaults(run=run_bake)
    info = sub.add_parser("info", help="armatures, hands and stored models of a .blend")
    info.add_argument("input", metavar="IN.blend")
    info.set_defaults(run=run_info)
    demo = sub.add_parser("demo", help="the sample scene end to end into out/")
    demo.add_argument("--out", default="out", help="output folder (default: out in the current folder)")
    demo.add_argument("--no-render", action="store_true", help="skip the before/after picture")
    demo.set_defaults(run=run_demo)
    return parser


# --- shared steps ------------------------------------------------------------------


def _ensure_registered():
    import bpy

    if not hasattr(bpy.types.Object, "relaxed_hand"):
        from . import blender

        blender.register()


def _open(path):
    import bpy

    if not os.path.isfile(path):
        raise CliError(f"the input file {path} does not exist")
    try:
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(path), load_ui=False)
    except RuntimeError as exc:
        raise CliError(f"cannot open {path}: {str(exc).strip().splitlines()[-1]}") from None
    _ensure_registered()


def _parse_frames(text):
    if text is None:
        return None
    try:
        a, b = text.split(":")
        a, b = int(a), int(b)
    except ValueError:
        raise CliError(f"bad frame range {text!r}: use A:B, e.g. 1:250") from None
    if b < a:
        raise CliError(f"bad frame range {text!r}: the end comes before the start")
    return a, b


def _parse_hands(text):
    sides = [s.strip().lower() for s in text.split(",") if s.strip()]
    bad = [s for s in sides if s not in ("left", "right")]
    if bad or not sides:
        raise CliError(f"bad --hands {text!r}: use left, right or left,right")
    return sides


def _armatures(name):
    import bpy

    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    if name:
        obj = bpy.data.objects.get(name)
        if obj is None:
            raise CliError(f"there is no object named {name!r}")
        if obj.type != "ARMATURE":
            raise CliError(f"the object {name!r} is a {obj.type.lower()}, not an armature")
        return [obj]
    if not arms:
        raise CliError("the file has no armature")
    return arms


def _hands_to_bake(obj, sides, log, passive=None, failed=None):
    """Detect (if needed) and build (if needed) the requested hands of one armature.  With a
    ``failed`` list, a hand that cannot be built is recorded there (armature, side, sentence)
    instead of stopping the others."""
    from .blender import building, hand_cache
    from .core.errors import RelaxedHandError

    if not len(obj.relaxed_hand.hands):
        building.detect_into(obj)
    out, built = [], {}
    for hand in obj.relaxed_hand.hands:
        if hand.side not in sides:
            continue
        if passive is not None:
            hand.passive_model = passive
        needs_build = not hand.model_id
        if not needs_build:
            try:
                km = hand_cache.hand_state(obj, hand)[0]
                differ = building.settings_differ(hand, km.hand) if passive is not None else ""
                if differ:
                    log(f"{obj.name} {hand.side}: {differ[:-1]}: rebuilding.")
                    needs_build = True
            except RelaxedHandError as exc:
                log(f"{obj.name} {hand.side}: {exc} Rebuilding.")
                needs_build = True
        if needs_build:
            t = time.perf_counter()
            try:
                building.build_now(obj, hand)
            except RelaxedHandError as exc:
                if failed is None:
                    raise
                # This hand is left out; the others still bake.
                failed.append((obj.name, hand.side, str(exc)))
                continue
            hand_cache.clear()
            built[hand.side] = time.perf_counter() - t
            log(f"{obj.name} {hand.side}: {hand.status}")
            if hand.last_error:
                log(f"{obj.name} {hand.side}: {hand.last_error}")
        out.append(hand)
    if not out and not (failed and any(f[0] == obj.name for f in failed)):
        raise CliError(f"the armature {obj.name!r} has no {' or '.join(sides)} hand")
    return out, built


def hand_report(obj, hand, build_seconds=None):
    """The report entry of one hand (documented in the README)."""
    from .blender import hand_cache

    km, rig_hand, _ = hand_cache.hand_state(obj, hand)
    tuned = km.hand
    rep = tuned.report
    return {
        "armature": obj.name,
        "side": hand.side,
        "mapping": rig_hand.mapping.to_dict(),
        "stiffness_N_m_per_rad": rep.get("stiffness_N_m_per_rad"),
        "damping_factors_s": tuned.damping_factors,
        "relaxation_time_simulated_s": rep.get("relaxation_time_simulated_s"),
        "calibration_residual_deg": rep.get("calibration_residual_deg"),
        "hand_mass_kg": rep.get("hand_mass_kg"),
        "passive_model": tuned.passive,
        "tenodesis": bool(tuned.tenodesis),
        "passive_law": rep.get("passive_law"),
        "model_bytes": len(hand.model_data) * 3 // 4,
        "grid": list(km.shape),
        "grid_step_deg": km.step_deg,
        "build_seconds": build_seconds if build_seconds is not None else km.build_seconds,
    }


def save_atomically(path):
    """Save the open file as ``path`` via a temp file renamed into place."""
    import bpy

    path = os.path.abspath(path)
    folder = os.path.dirname(path)
    if not os.path.isdir(folder):
        raise CliError(f"the output folder {folder} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=".relaxed_hand_", suffix=".blend", dir=folder)
    os.close(fd)
    try:
        bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True, compress=True)
        os.replace(tmp, path)
    finally:
        for leftover in (tmp, tmp + "1"):
            if os.path.exists(leftover):
                os.unlink(leftover)
    return path


def _write_json(path, data):
    path = os.path.abspath(path)
    fd, tmp = tempfile.mkstemp(prefix=".relaxed_hand_", suffix=".json", dir=os.path.dirname(path) or ".")
    with os.fdopen(fd, "w") as f:
        json.dump(data, f, indent=2, default=float)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it private; a report is not
    os.replace(tmp, path)


# --- commands --------------------------------------------------------------------


def run_bake(args, log=print):
    import bpy

    from .blender import baking

    frames = _parse_frames(args.frames)
    sides = _parse_hands(args.hands)
    if args.mode not in baking.MODES:
        raise CliError(f"bad --mode {args.mode!r}: use kinematic or dynamic")
    if os.path.abspath(args.output) == os.path.abspath(args.input):
        raise CliError("the output must be another file: the input is never modified")
    if args.report and not os.path.isdir(os.path.dirname(os.path.abspath(args.report))):
        raise CliError(f"the report folder {os.path.dirname(os.path.abspath(args.report))} does not exist")
    _open(args.input)
    report = {"input": os.path.abspath(args.input), "output": os.path.abspath(args.output),
              "blender": bpy.app.version_string, "hands": [], "bakes": []}
    failed = []
    for obj in _armatures(args.armature):
        if not args.armature and not _has_hands(obj):
            continue
        hands, built = _hands_to_bake(obj, sides, log, args.passive, failed)
        if not hands:
            continue
        _warn_ik(obj, hands)
        bake = baking.bake(bpy.context.scene, obj, hands, args.mode, frames, args.preroll)
        bake["armature"] = obj.name
        log(f"{obj.name}: baked {bake['mode']} {', '.join(bake['hands'])} frames {bake['frames'][0]}-"
            f"{bake['frames'][1]}, {bake['keys_written']} keys in {bake['seconds']:.2f} s")
        for side, at in bake.get("cuts", {}).items():
            log(f"{obj.name} {side}: the animation cuts at frame(s) {', '.join(map(str, at))} (the forearm jumps "
                "farther than an arm moves in a frame): the simulation restarted there from the relaxed pose")
        report["hands"] += [hand_report(obj, h, built.get(h.side)) for h in hands]
        report["bakes"].append(bake)
    report["failed"] = [{"armature": a, "side": side, "error": why} for a, side, why in failed]
    if not report["bakes"]:
        if failed:
            raise CliError(f"no hand could be baked: the {failed[0][1]} hand of {failed[0][0]!r}: {failed[0][2]}")
        raise CliError("no armature in the file has a hand")
    save_atomically(args.output)
    log(f"wrote {os.path.abspath(args.output)}")
    if args.report:
        _write_json(args.report, report)
        log(f"report -> {os.path.abspath(args.report)}")
    for armature_name, side, why in failed:
        print(f"relaxed_hand: error: the {side} hand of {armature_name!r} was not baked: {why}", file=sys.stderr)
    return 1 if failed else 0


def _warn_ik(obj, hands):
    """One line on stderr per hand whose arm is in IK mode: its keys go onto FK controls that
    do not show until the arm is switched to FK."""
    from .blender import building
    from .blender.hand_props import mapping_from_props

    for hand in hands:
        warning = building.ik_warning(obj, mapping_from_props(hand))
        if warning:
            print(f"relaxed_hand: warning: {obj.name} {hand.side} hand: {warning}.", file=sys.stderr)


def _has_hands(obj):
    from .blender import armature

    if len(obj.relaxed_hand.hands):
        return True
    try:
        return bool(armature.find_hands(obj))
    except Exception:
        return False


def run_info(args, log=print):
    import bpy

    from .blender import armature, building, hand_cache

    _open(args.input)
    arms = [o for o in bpy.data.objects if o.type == "ARMATURE"]
    log(f"{os.path.basename(args.input)}: {len(arms)} armature(s), scene frames "
        f"{bpy.context.scene.frame_start}-{bpy.context.scene.frame_end} at {bpy.context.scene.render.fps} fps")
    for obj in arms:
        log(f"armature {obj.name!r} ({len(obj.data.bones)} bones)")
        try:
            found = armature.find_hands(obj)
        except Exception as exc:
            log(f"  cannot read: {exc}")
            continue
        if not found:
            log("  no hands found")
        for m in found:
            log(f"  {m.side} hand ({m.source}): forearm {m.forearm}, hand {m.hand}")
            for digit, chain in m.digits.items():
                log(f"    {digit}: {', '.join(chain)}")
            if m.skipped:
                log(f"    skipped: {', '.join(m.skipped)}")
        for hand in obj.relaxed_hand.hands:
            if hand.model_id:
                try:
                    km = hand_cache.hand_state(obj, hand)[0]
                    log(f"  stored model, {hand.side}: {hand.status}")
                    log(f"    passive model: {building.model_label(km.hand)}")
                except Exception as exc:
                    log(f"  stored model, {hand.side}: unusable: {exc}")
    return 0


def _demo_picture(scene, obj, original, physiological, out, log):
    """The rest pose, the paper's model and the physiological model of the left hand (the
    sample's raised palm-up frames are the left hand's), each baked kinematically; the
    paper's hand is built after the file was written, so the file keeps the default."""
    import bpy

    from .blender import baking, building, demo_render, hand_cache
    from .blender.hand_props import mapping_from_props

    left = next(h for h in obj.relaxed_hand.hands if h.side == "left")
    left.passive_model = "paper"
    building.build_now(obj, left)
    hand_cache.clear()
    log(f"{obj.name} left: {left.status}")
    paper = baking.bake(scene, obj, [left], "kinematic")
    rows = [("rest", original), ("paper", bpy.data.actions[paper["action"]]), ("physiological", physiological)]
    return demo_render.model_rows_picture(scene, obj, rows, mapping_from_props(left),
                                          os.path.join(out, "passive_models.png"), log=log)


def run_demo(args, log=print):
    """The sample scene end to end (what ``make demo`` runs)."""
    import bpy

    from .blender import baking

    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    sample = os.path.join(ROOT, "samples", "gesture.blend")
    if not os.path.isfile(sample):
        raise CliError("the demo needs samples/gesture.blend from the source checkout; "
                       "the installed extension does not ship it")
    _open(sample)
    obj = bpy.data.objects["metarig"]
    hands, built = _hands_to_bake(obj, ["left", "right"], log)
    scene = bpy.context.scene
    original = obj.animation_data.action
    report = {"input": sample, "blender": bpy.app.version_string, "hands": [], "bakes": []}
    for mode in ("kinematic", "dynamic"):
        bake = baking.bake(scene, obj, hands, mode)
        bake["armature"] = obj.name
        report["bakes"].append(bake)
        log(f"baked {mode}: {bake['keys_written']} keys in {bake['seconds']:.2f} s "
            f"(scene evaluation {bake['scene_evaluation_seconds']:.2f} s) -> action {bake['action']!r}")
        if mode == "kinematic":
            kept = bpy.data.actions[bake["action"]]
            kept.use_fake_user = True  # keep the kinematic bake beside the dynamic one
            baking.restore_original(obj)
    report["hands"] = [hand_report(obj, h, built.get(h.side)) for h in hands]
    blend = save_atomically(os.path.join(out, "gesture_relaxed.blend"))
    report["output"] = blend
    log(f"wrote {blend}")
    if not args.no_render:
        report["picture"] = _demo_picture(scene, obj, original, kept, out, log)
    _write_json(os.path.join(out, "report.json"), report)
    log(f"report -> {os.path.join(out, 'report.json')}")
    return 0


# --- entry points ------------------------------------------------------------------


def main(argv=None):
    """Run a command; returns the exit status (0; 1 if a bake left a hand out; 2 for bad input)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
        if not getattr(args, "run", None):
            raise CliError("no command given: use bake, info or demo (see --help)")
        return args.run(args)
    except CliError as exc:
        print(f"relaxed_hand: error: {exc}", file=sys.stderr)
        return 2
    except SystemExit as exc:  # --help
        return int(exc.code or 0)
    except Exception as exc:
        from .core.errors import RelaxedHandError

        if isinstance(exc, RelaxedHandError):
            print(f"relaxed_hand: error: {exc}", file=sys.stderr)
            return 2
        raise


def blender_command(argv):
    """``blender -c relaxed_hand ...`` (registered with bpy.utils.register_cli_command)."""
    return main(argv)
