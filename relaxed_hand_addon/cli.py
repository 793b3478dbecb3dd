"""The command line, one code path behind all three entry points.

    python -m relaxed_hand_addon COMMAND ...           (the pip bpy module)
    blender -b -c relaxed_hand COMMAND ...             (bpy.utils.register_cli_command)
    blender -b IN.blend --python-expr "import relaxed_hand_addon.cli as c; c.main(['bake', ...])"

Commands
--------
build IN.blend -o OUT.blend [--armature NAME] [--hands left,right] [--passive physiological|paper]
      [--grid-step DEG] [--force] [--report R.json]
     Build and store the hands' models (those not up to date), write OUT atomically.
bake IN.blend -o OUT.blend [--armature NAME] [--hands left,right] [--mode kinematic|dynamic]
     [--frames A:B] [--preroll 24f|1.0s] [--passive physiological|paper] [--report R.json]
     Bake, building the hands that have no (fitting) stored model first; write OUT atomically.
bake-many SHOT.blend... [--shot-list FILE] --out-dir DIR [--jobs N] [--mode M] [--hands H]
     [--preroll D] [--passive P] [--force] [--report R.json] [--command CMD]
     One worker process per shot, N at a time; shots whose output is up to date are skipped.
info IN.blend   Armatures, detected hands and their mapping, stored models.
demo [--out DIR]  The sample scene end to end: build, bake both modes, save, report, picture.

IN is never modified.  On a terminal, long work shows a progress bar with an ETA.
Exit status 0 on success; 2 with one line on stderr for any bad input; 1 when OUT was
written but a hand could not be built (one line on stderr per such hand; the others baked),
or when a shot of bake-many failed (one line on stderr per shot; the others baked).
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


def _common(p, passive_help):
    p.add_argument("input", metavar="IN.blend")
    p.add_argument("-o", "--output", required=True, metavar="OUT.blend")
    p.add_argument("--armature", help="the armature object (default: every one with hands)")
    p.add_argument("--hands", default="left,right", help="left, right or left,right (default)")
    p.add_argument("--passive", choices=("physiological", "paper"), help=passive_help)
    p.add_argument("--report", metavar="R.json", help="write a JSON report")
    p.add_argument("--model-cache", metavar="DIR",
                   help="a folder of built models: a hand built before from the same rig and settings is "
                        "loaded from there, and new builds are added")


def _bake_options(p):
    p.add_argument("--mode", default="kinematic", help="kinematic (default) or dynamic")
    p.add_argument("--preroll", metavar="DURATION",
                   help="dynamic only: simulate holding the first pose this long first: frames (24f, or 24) "
                        "or seconds (1.0s)")


def build_parser():
    parser = _Parser(prog="relaxed_hand", description="Relaxed Hand: passive hands under gravity.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    build = sub.add_parser("build", help="build and store the hands' models in a copy of a .blend")
    _common(build, "the passive joint model (default: each hand's own setting)")
    build.add_argument("--grid-step", type=float, metavar="DEG",
                       help="grid spacing in degrees: 1, 2 (default), 3, 5, 6 or 10")
    build.add_argument("--force", action="store_true", help="rebuild models that are up to date too")
    build.set_defaults(run=run_build)
    bake = sub.add_parser("bake", help="bake relaxed hands into a copy of a .blend")
    _common(bake, "the passive joint model; a stored model of the other one is rebuilt "
                  "(default: each hand's own setting, and stored models as they are)")
    _bake_options(bake)
    bake.add_argument("--frames", help="A:B, inclusive (default: the scene's range)")
    bake.add_argument("--colliders", metavar="NAME,NAME",
                      help="the objects the hands rest on (stored in OUT); default: the armature's own list")
    bake.add_argument("--body-colliders", action="store_true",
                      help="add capsules on the character's thighs, hips, torso, head and other arm first")
    bake.set_defaults(run=run_bake)
    many = sub.add_parser("bake-many", help="bake many shots in parallel worker processes")
    many.add_argument("shots", nargs="*", metavar="SHOT.blend")
    many.add_argument("--shot-list", metavar="FILE",
                      help="a text file of shot paths, one per line (# comments; relative to the file)")
    many.add_argument("--out-dir", required=True, metavar="DIR", help="where OUT/<shot name> is written")
    many.add_argument("--jobs", type=int, help="worker processes (default: the machine's cores)")
    many.add_argument("--hands", default="left,right", help="left, right or left,right (default)")
    many.add_argument("--passive", choices=("physiological", "paper"), help="as for bake")
    _bake_options(many)
    many.add_argument("--force", action="store_true", help="bake shots whose output is up to date too")
    many.add_argument("--report", metavar="R.json", help="write a JSON summary")
    many.add_argument("--model-cache", metavar="DIR",
                      help="the workers' folder of built models (default: DIR/.relaxed_hand/models, so a "
                           "character's hands are built once for all its shots)")
    many.add_argument("--no-model-cache", action="store_true", help="every shot builds its own hands")
    many.add_argument("--command", dest="worker_command", metavar="CMD",
                      help="how a worker runs Relaxed Hand (default: this same Blender or Python)")
    many.set_defaults(run=run_bake_many)
    info = sub.add_parser("info", help="armatures, hands and stored models of a .blend")
    info.add_argument("input", metavar="IN.blend")
    info.set_defaults(run=run_info)
    demo = sub.add_parser("demo", help="the sample scene end to end into out/")
    demo.add_argument("--out", default="out", help="output folder (default: out in the current folder)")
    demo.add_argument("--no-render", action="store_true", help="skip the before/after picture")
    demo.set_defaults(run=run_demo)
    return parser


# --- shared steps ------------------------------------------------------------------


def _open(path):
    import bpy

    if not os.path.isfile(path):
        raise CliError(f"the input file {path} does not exist")
    try:
        bpy.ops.wm.open_mainfile(filepath=os.path.abspath(path), load_ui=False)
    except RuntimeError as exc:
        raise CliError(f"cannot open {path}: {str(exc).strip().splitlines()[-1]}") from None
    from .api import ensure_registered

    ensure_registered()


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


def _check_output(args):
    if os.path.abspath(args.output) == os.path.abspath(args.input):
        raise CliError("the output must be another file: the input is never modified")
    folder = os.path.dirname(os.path.abspath(args.output))
    if not os.path.isdir(folder):
        raise CliError(f"the output folder {folder} does not exist")
    if getattr(args, "report", None) and not os.path.isdir(os.path.dirname(os.path.abspath(args.report))):
        raise CliError(f"the report folder {os.path.dirname(os.path.abspath(args.report))} does not exist")


def _report_head(args):
    import bpy

    from .version import __version__

    return {"input": os.path.abspath(args.input), "output": os.path.abspath(args.output),
            "blender": bpy.app.version_string, "relaxed_hand": __version__, "hands": [], "failed": []}


def _for_each_armature(args, sides, call, progress):
    """Run ``call(obj, share)`` (an api call) on each armature to work on; returns the results
    and the failed hands as (armature, side, sentence).  ``share`` is the armature's slice of
    the progress bar."""
    from .core.errors import NoHandError

    objs = [o for o in _armatures(args.armature) if args.armature or _has_hands(o)]
    results, failed = [], []
    for n, obj in enumerate(objs):
        share = (lambda f, n=n: progress.update((n + f) / len(objs), obj.name))
        try:
            result = call(obj, share)
        except NoHandError as exc:
            if args.armature or len(objs) == 1:
                raise CliError(_lower_first(str(exc)).rstrip(".")) from None
            continue  # another armature of the file has the hands asked for
        for line in result.messages:
            progress.line(line)
        failed += [(obj.name, side, why) for side, why in result.failed.items()]
        results.append(result)
    return results, failed


def _lower_first(text):
    return text[:1].lower() + text[1:]


def _print_failed(failed, what):
    """One stderr line per hand that was not built or baked."""
    for armature_name, side, why in failed:
        print(f"relaxed_hand: error: the {side} hand of {armature_name!r} was not {what}: {why}", file=sys.stderr)


def run_bake(args, log=print):
    from . import api
    from .blender.bake import baking
    from .progress import Progress

    frames = _parse_frames(args.frames)
    sides = _parse_hands(args.hands)
    if args.mode not in baking.MODES:
        raise CliError(f"bad --mode {args.mode!r}: use kinematic or dynamic")
    if args.preroll is not None and args.mode == "kinematic":
        raise CliError("--preroll applies to dynamic bakes only: drop it, or add --mode dynamic")
    preroll = _parse_preroll(args.preroll)
    _check_output(args)
    _open(args.input)
    report = {**_report_head(args), "bakes": []}
    with Progress(f"baking {os.path.basename(args.input)}") as progress:
        def bake_one(obj, share):
            if args.colliders is not None:
                api.set_colliders(obj, [n.strip() for n in args.colliders.split(",") if n.strip()])
            if args.body_colliders:
                made = api.add_body_colliders(obj)
                progress.line(f"{obj.name}: added body colliders {', '.join(made) or '(none new)'}")
            result = api.bake(obj, sides, args.mode, frames=frames, preroll=preroll, passive=args.passive, keep_going=True,
                              progress=share, model_cache=args.model_cache)
            _warn_ik(obj, [h for h in obj.relaxed_hand.hands if h.side in result.hands])
            bake = result.bake
            progress.line(f"{obj.name}: baked {bake['mode']} {', '.join(bake['hands'])} frames {bake['frames'][0]}-"
                          f"{bake['frames'][1]}, {bake['keys_written']} keys in {bake['seconds']:.2f} s"
                          + ("" if result.built or result.from_cache else " (stored models)"))
            return result

        results, failed = _for_each_armature(args, sides, bake_one, progress)
    for result in results:
        report["hands"] += list(result.hands.values())
        report["bakes"].append(result.bake)
    return _finish(args, report, failed, "baked", bool(report["bakes"]), log)


def run_build(args, log=print):
    from . import api
    from .progress import Progress

    sides = _parse_hands(args.hands)
    _check_output(args)
    _open(args.input)
    report = _report_head(args)
    with Progress(f"building {os.path.basename(args.input)}") as progress:
        def build_one(obj, share):
            result = api.build(obj, sides, passive=args.passive, grid_step=args.grid_step, force=args.force,
                               keep_going=True, progress=share, model_cache=args.model_cache)
            _warn_ik(obj, [h for h in obj.relaxed_hand.hands if h.side in result.hands])
            for side in result.up_to_date:
                progress.line(f"{obj.name} {side}: the stored model is up to date (--force rebuilds it)")
            return result

        results, failed = _for_each_armature(args, sides, build_one, progress)
    for result in results:
        report["hands"] += list(result.hands.values())
    return _finish(args, report, failed, "built", bool(report["hands"]), log)


def _finish(args, report, failed, verb, done, log):
    """Write OUT (and the report) when something was ``done``; one stderr line per failed
    hand; the exit status (1 when a hand failed)."""
    report["failed"] = [{"armature": a, "side": side, "error": why} for a, side, why in failed]
    if not done:
        if failed:
            raise CliError(f"no hand could be {verb}: the {failed[0][1]} hand of {failed[0][0]!r}: {failed[0][2]}")
        raise CliError("no armature in the file has a hand")
    save_atomically(args.output)
    log(f"wrote {os.path.abspath(args.output)}")
    if args.report:
        _write_json(args.report, report)
        log(f"report -> {os.path.abspath(args.report)}")
    _print_failed(failed, verb)
    return 1 if failed else 0


def run_bake_many(args, log=print):
    """Bake shots in parallel worker processes (see :mod:`.batch`); exit 1 if any shot failed."""
    from . import batch
    from .progress import Progress

    sides = _parse_hands(args.hands)
    if args.mode not in ("kinematic", "dynamic"):
        raise CliError(f"bad --mode {args.mode!r}: use kinematic or dynamic")
    if args.preroll is not None and args.mode == "kinematic":
        raise CliError("--preroll applies to dynamic bakes only: drop it, or add --mode dynamic")
    _parse_preroll(args.preroll)
    jobs = (os.cpu_count() or 1) if args.jobs is None else args.jobs
    if jobs < 1:
        raise CliError(f"bad --jobs {args.jobs}: use 1 or more worker processes")
    if args.report and not os.path.isdir(os.path.dirname(os.path.abspath(args.report))):
        raise CliError(f"the report folder {os.path.dirname(os.path.abspath(args.report))} does not exist")
    try:
        inputs = list(args.shots) + (batch.read_shot_list(args.shot_list) if args.shot_list else [])
        shots = batch.plan(inputs, args.out_dir)
    except batch.BatchError as exc:
        raise CliError(str(exc)) from None
    if os.path.exists(args.out_dir) and not os.path.isdir(args.out_dir):
        raise CliError(f"--out-dir {args.out_dir} is a file, not a folder")
    os.makedirs(args.out_dir, exist_ok=True)
    options = {"mode": args.mode, "hands": ",".join(sides), "preroll": args.preroll, "passive": args.passive}
    command = batch.worker_command(args.worker_command)
    cache = None if args.no_model_cache else (args.model_cache or os.path.join(args.out_dir, batch.RECORDS, "models"))
    runner = batch.Batch(shots, options, min(jobs, len(shots)), command, force=args.force,
                         model_cache=cache and os.path.abspath(cache))
    t0 = time.perf_counter()
    progress = Progress(f"bake-many ({runner.jobs} jobs)")
    width = len(str(len(shots)))

    def done(shot, n, total):
        if shot.status == "baked":
            keys = sum(b.get("keys_written", 0) for b in shot.report.get("bakes", []))
            what = f"baked {keys} keys in {shot.seconds:.1f} s -> {shot.output}"
        elif shot.status == "skipped":
            what = f"skipped: up to date ({shot.output}; --force bakes it again)"
        else:
            what = f"FAILED: {shot.reason}"
        progress.line(f"[{n:{width}d}/{total}] {shot.name}: {what}")
        progress.update(n / total, f"{n}/{total} shots")

    try:
        with progress:
            runner.run(on_done=done, on_tick=lambda n, total: progress.update(n / total, f"{n}/{total} shots"))
    except KeyboardInterrupt:
        print("relaxed_hand: error: interrupted; the shots being baked were stopped and left unwritten",
              file=sys.stderr)
        return 130
    seconds = time.perf_counter() - t0
    result = batch.summary(shots, runner.jobs, seconds)
    log(f"bake-many: {result['baked']} baked, {result['skipped']} skipped, {result['failed']} failed "
        f"in {seconds:.1f} s with {runner.jobs} job(s)")
    for shot in shots:
        if shot.status == "failed":
            print(f"relaxed_hand: error: {shot.input}: {shot.reason}", file=sys.stderr)
    if args.report:
        _write_json(args.report, result)
        log(f"report -> {os.path.abspath(args.report)}")
    return 1 if result["failed"] else 0


def _parse_preroll(text):
    """The --preroll text checked for its form (converted to seconds with the scene's rate later)."""
    from . import api
    from .core.errors import RelaxedHandError

    if text is None:
        return 0
    try:
        api.parse_duration(text, 24.0)
    except RelaxedHandError as exc:
        raise CliError(f"bad --preroll {text!r}: {_lower_first(str(exc)).rstrip('.')}") from None
    return text


def _warn_ik(obj, hands):
    """One line on stderr per hand whose arm is in IK mode: its keys go onto FK controls that
    do not show until the arm is switched to FK."""
    from .blender.build import building
    from .blender.common.hand_props import mapping_from_props

    for hand in hands:
        warning = building.ik_warning(obj, mapping_from_props(hand))
        if warning:
            print(f"relaxed_hand: warning: {obj.name} {hand.side} hand: {warning}.", file=sys.stderr)


def _has_hands(obj):
    from .blender.common import armature

    if len(obj.relaxed_hand.hands):
        return True
    try:
        return bool(armature.find_hands(obj))
    except Exception:
        return False


def run_info(args, log=print):
    import bpy

    from .blender.common import armature
    from .blender.build import building
    from .blender.common import built_hands, colliders, tension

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
        rests_on = colliders.describe(obj)
        if rests_on:
            log(f"  colliders: {', '.join(rests_on)}")
        for index, hand in enumerate(obj.relaxed_hand.hands):
            if hand.model_id:
                try:
                    km = built_hands.built_hand(obj, hand)[0]
                    log(f"  stored model, {hand.side}: {hand.status}")
                    log(f"    passive model: {building.model_label(km.hand)}")
                    log(f"    {tension.describe(obj, index, hand)}")
                except Exception as exc:
                    log(f"  stored model, {hand.side}: unusable: {exc}")
    return 0


def _demo_picture(scene, obj, original, physiological, out, log):
    """The rest pose, the paper's model and the physiological model of the left hand (the
    sample's raised palm-up frames are the left hand's), each baked kinematically; the
    paper's hand is built after the file was written, so the file keeps the default."""
    import bpy

    from .blender.bake import baking
    from .blender.build import building
    from .demo import render
    from .blender.common import built_hands
    from .blender.common.hand_props import mapping_from_props

    left = next(h for h in obj.relaxed_hand.hands if h.side == "left")
    left.passive_model = "paper"
    building.build_now(obj, left)
    built_hands.forget()
    log(f"{obj.name} left: {left.status}")
    paper = baking.bake(scene, obj, [left], "kinematic")
    rows = [("rest", original), ("paper", bpy.data.actions[paper["action"]]), ("physiological", physiological)]
    return render.model_rows_picture(scene, obj, rows, mapping_from_props(left),
                                          os.path.join(out, "passive_models.png"), log=log)


def _demo_pointing(out, models, log):
    """The pointing gesture (samples/pointing.blend: a keyed pointing hand held under tension,
    released while the arm moves, held again) baked both ways into out/pointing_relaxed.blend,
    each bake kept as an action; returns the bakes' reports."""
    import bpy

    from . import api
    from .blender.bake import baking

    _open(os.path.join(ROOT, "samples", "pointing.blend"))
    obj = bpy.data.objects["metarig"]
    api.build(obj, model_cache=models)
    scene = bpy.context.scene
    bakes = []
    for mode in ("kinematic", "dynamic"):
        bake = baking.bake(scene, obj, list(obj.relaxed_hand.hands), mode)
        bakes.append(bake)
        bpy.data.actions[bake["action"]].use_fake_user = True
        log(f"pointing gesture, baked {mode} (tension keyed: {', '.join(bake['tension_keyed']) or 'none'}) "
            f"-> action {bake['action']!r}")
        if mode == "kinematic":
            baking.restore_original(obj)
    blend = save_atomically(os.path.join(out, "pointing_relaxed.blend"))
    log(f"wrote {blend}")
    return {"output": blend, "bakes": bakes}


def _demo_table(out, models, log, picture=True):
    """The right hand lowered onto a table (samples/table.blend, the table its armature's
    collider): baked kinematic without the collider (through the table), kinematic and dynamic
    with it (resting on it) into out/table_relaxed.blend, the three actions kept (the dynamic
    one active); with ``picture``, the three in rows at a few frames in out/contact.png.
    Returns the bakes' reports (and the picture's path)."""
    import bpy

    from . import api
    from .blender.bake import baking
    from .blender.common.hand_props import mapping_from_props
    from .demo import render

    _open(os.path.join(ROOT, "samples", "table.blend"))
    obj = bpy.data.objects["metarig"]
    api.build(obj, "right", model_cache=models)
    scene = bpy.context.scene
    hand = next(h for h in obj.relaxed_hand.hands if h.side == "right")
    rows, bakes = [], []
    resting_on = [c.object for c in obj.relaxed_hand.colliders if c.object is not None]
    for mode, label, contact_on in (("kinematic", "no contact", False), ("kinematic", "kinematic", True),
                                    ("dynamic", "dynamic", True)):
        api.set_colliders(obj, resting_on if contact_on else [])
        bake = baking.bake(scene, obj, [hand], mode)
        bakes.append(bake)
        action = bpy.data.actions[bake["action"]]
        action.use_fake_user = True
        rows.append((label, action))
        contact = bake["contact"].get("right")
        log(f"table, baked {mode}" + (f" on the table: {contact['frames_in_contact']} frames in contact, deepest "
                                      f"{contact['deepest_mm']} mm" if contact else " without its collider"))
        if mode == "kinematic":
            baking.restore_original(obj)
    result = {"bakes": bakes, "output": save_atomically(os.path.join(out, "table_relaxed.blend"))}
    log(f"wrote {result['output']}")
    if picture:
        result["picture"] = render.model_rows_picture(scene, obj, rows, mapping_from_props(hand),
                                                      os.path.join(out, "contact.png"), frames=(12, 24, 36, 60), log=log,
                                                      keep=[c.object for c in obj.relaxed_hand.colliders])
    return result


def run_demo(args, log=print):
    """The sample scene end to end (what ``make demo`` runs)."""
    import bpy

    from . import api
    from .blender.bake import baking

    out = os.path.abspath(args.out)
    os.makedirs(out, exist_ok=True)
    sample = os.path.join(ROOT, "samples", "gesture.blend")
    if not os.path.isfile(sample):
        raise CliError("the demo needs samples/gesture.blend from the source checkout; "
                       "the installed extension does not ship it")
    models = os.path.join(out, ".models")  # the pointing scene's rig is the same: built once
    _open(sample)
    obj = bpy.data.objects["metarig"]
    built = api.build(obj, model_cache=models)
    for line in built.messages:
        log(line)
    hands = list(obj.relaxed_hand.hands)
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
    report["hands"] = list(built.hands.values())
    blend = save_atomically(os.path.join(out, "gesture_relaxed.blend"))
    report["output"] = blend
    log(f"wrote {blend}")
    if not args.no_render:
        report["picture"] = _demo_picture(scene, obj, original, kept, out, log)
    report["pointing"] = _demo_pointing(out, models, log)
    report["table"] = _demo_table(out, models, log, picture=not args.no_render)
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
            raise CliError("no command given: use build, bake, bake-many, info or demo (see --help)")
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
