"""Relaxed Hand from Blender Python: detect, build, bake, restore and live, per armature.

    import bpy
    from relaxed_hand_addon import api as relaxed_hand      # bl_ext.<repo>.relaxed_hand when installed

    arm = bpy.data.objects["metarig"]
    relaxed_hand.build(arm)                                  # both hands; stored models that fit are kept
    result = relaxed_hand.bake(arm, hands="left", mode="dynamic", frames=(1, 240), preroll="24f")
    print(result.keys_written, result.seconds, result.hands["left"]["calibration_residual_deg"])
    relaxed_hand.restore(arm)                                # the animator's action active again

Hands are given as ``"left"``, ``"right"``, ``"both"`` (the default), ``"left,right"`` or a list of
sides; the armature as an object or its name.  Every function registers the add-on if it is not
registered yet.  A user error raises :class:`~relaxed_hand_addon.core.errors.RelaxedHandError`
(or a subclass) with one sentence, and leaves the file as it was.

This is the code path the operators' building blocks and the command line share: the command line
is this module plus opening and saving files.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Optional, Sequence, Union

from .core.errors import NoHandError, RelaxedHandError

Armature = Any  # a bpy armature object, or its name
Hands = Union[None, str, Sequence[str]]  # "left", "right", "both", "left,right" or a list
Progress = Optional[Callable[[float], None]]

SIDES = ("left", "right")


@dataclass
class Result:
    """What a call did.  ``hands``: per side, the figures of the hand (the report's entry, see
    docs/command-line.md); ``built``: per side built in this call, its build time in seconds;
    ``from_cache``: the sides loaded from a model cache instead; ``up_to_date``: the sides whose
    stored model was kept; ``failed``: per side that could not be built (with ``keep_going``),
    its sentence; ``messages``: lines worth showing (rebuild reasons, warnings, cuts)."""

    armature: str
    hands: dict = field(default_factory=dict)
    built: dict = field(default_factory=dict)
    from_cache: list = field(default_factory=list)
    up_to_date: list = field(default_factory=list)
    failed: dict = field(default_factory=dict)
    messages: list = field(default_factory=list)
    seconds: float = 0.0
    keys_written: int = 0
    bake: Optional[dict] = None  # the bake's own report (mode, frames, action, timings, cuts), when one ran

    def to_dict(self) -> dict:
        return {"armature": self.armature, "hands": self.hands, "built": self.built, "from_cache": self.from_cache,
                "up_to_date": self.up_to_date,
                "failed": self.failed, "messages": self.messages, "seconds": self.seconds,
                "keys_written": self.keys_written, "bake": self.bake}


# --- plain values in ---------------------------------------------------------------


def parse_sides(hands: Hands) -> tuple:
    """``"left"``, ``"right"``, ``"both"``/None, ``"left,right"`` or a list -> a tuple of sides."""
    if hands is None:
        return SIDES
    items = hands.split(",") if isinstance(hands, str) else list(hands)
    sides = []
    for item in items:
        side = str(item).strip().lower()
        if side == "both" or side == "all":
            sides += [s for s in SIDES if s not in sides]
        elif side in SIDES:
            sides += [side] if side not in sides else []
        elif side:
            raise RelaxedHandError(f"{item!r} is not a hand: use 'left', 'right' or 'both'.")
    if not sides:
        raise RelaxedHandError(f"No hand given in {hands!r}: use 'left', 'right' or 'both'.")
    return tuple(sides)


_DURATION = re.compile(r"^\s*([0-9]*\.?[0-9]+)\s*(f|frames?|s|sec|seconds?)?\s*$", re.IGNORECASE)


def parse_duration(value: Union[int, float, str], fps: float) -> float:
    """A pre-roll as seconds: ``"24f"``/``"24"``/24 (frames, the default unit, as the peers
    count), ``"1.0s"`` (seconds).  Raises RelaxedHandError with the accepted forms."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        frames, unit = float(value), "f"
    else:
        m = _DURATION.match(str(value))
        if m is None:
            raise RelaxedHandError(f"The pre-roll {value!r} is not a duration: give frames (24f, or 24) or seconds (1.0s).")
        frames, unit = float(m.group(1)), (m.group(2) or "f").lower()
    if frames != frames or frames < 0 or frames == float("inf"):
        raise RelaxedHandError(f"The pre-roll {value!r} must be a finite duration of zero or more.")
    seconds = frames if unit.startswith("s") else frames / fps
    if seconds > 60.0:
        raise RelaxedHandError(f"The pre-roll {value!r} is {seconds:.0f} s; at most 60 s is taken (a hand settles in about 1 s).")
    return seconds


def ensure_registered() -> None:
    """Register the add-on in this Blender session if it is not (scripts run before it is
    enabled, the pip bpy module)."""
    import bpy

    if not hasattr(bpy.types.Object, "relaxed_hand"):
        from . import blender

        blender.register()  # without ``blender -c relaxed_hand``: a script does not need it


def armature_object(armature: Armature):
    """The armature object given as an object or a name; RelaxedHandError otherwise."""
    import bpy

    ensure_registered()
    obj = bpy.data.objects.get(armature) if isinstance(armature, str) else armature
    if obj is None:
        raise RelaxedHandError(f"There is no object named {armature!r} in this file.")
    if getattr(obj, "type", None) != "ARMATURE":
        kind = getattr(obj, "type", type(obj).__name__)
        raise RelaxedHandError(f"{getattr(obj, 'name', obj)!r} is a {str(kind).lower()}, not an armature object.")
    return obj


def _hands_of(obj, sides):
    """The requested hands' property groups (detecting first when the armature has none)."""
    from .blender.build import building

    if not len(obj.relaxed_hand.hands):
        building.detect_into(obj)
    hands = [h for h in obj.relaxed_hand.hands if h.side in sides]
    missing = [s for s in sides if s not in {h.side for h in hands}]
    return hands, missing


# --- the calls -----------------------------------------------------------------------


def detect(armature: Armature) -> list:
    """Find the armature's hands (keeping the settings of sides it already has); returns the
    sides found."""
    from .blender.build import building

    obj = armature_object(armature)
    return [m.side for m in building.detect_into(obj)]


def stale_reason(obj, hand, grid_step: Optional[int] = None) -> str:
    """Why a hand's stored model cannot be used as it is ("" when it can): none, corrupted,
    no longer fitting the rig, or built with other passive-model settings or grid."""
    from .blender.build import building
    from .blender.common import built_hands

    if not hand.model_id:
        return "not built yet"
    try:
        km = built_hands.built_hand(obj, hand)[0]
    except RelaxedHandError as exc:
        return str(exc).rstrip(".")
    differ = building.settings_differ(hand, km.hand)
    if differ:
        return differ.rstrip(".")
    step = float(hand.grid_step if grid_step is None else grid_step)
    if abs(step - km.step_deg) > 1e-9:
        return f"the stored model's grid is {km.step_deg:g} degrees, {step:g} asked"
    return ""


def build(armature: Armature, hands: Hands = "both", *, passive: Optional[str] = None,
          tenodesis: Optional[bool] = None, grid_step: Optional[int] = None, force: bool = False,
          keep_going: bool = False, progress: Progress = None, model_cache: Optional[str] = None) -> Result:
    """Build (tune and sample) the hands that need it, and store their models in the file.

    A hand whose stored model still fits the rig and was built with the hand's settings is left
    as it is (``result.up_to_date``) unless ``force``.  ``passive`` ("physiological" or "paper"),
    ``tenodesis`` and ``grid_step`` (degrees: 1, 2, 3, 5, 6 or 10) set the hands' settings first.
    With ``keep_going`` a hand that cannot be built is recorded in ``result.failed`` and the
    others are built; otherwise the first such hand raises (the ones built before it are kept).
    ``progress(fraction)`` is called as the work goes.  ``model_cache``: a folder of built
    models (see :mod:`.core.build_cache`): a hand built before from the same inputs (rig, settings,
    add-on version) is loaded from there, and a new build is added to it.
    """
    from .blender.build import building
    from .blender.common import built_hands

    t0 = time.perf_counter()
    obj = armature_object(armature)
    sides = parse_sides(hands)
    if passive is not None and passive not in ("physiological", "paper"):
        raise RelaxedHandError(f"The passive model {passive!r} is unknown: use 'physiological' or 'paper'.")
    step = None
    if grid_step is not None:
        step = f"{float(grid_step):g}"
        if step not in {"1", "2", "3", "5", "6", "10"}:
            raise RelaxedHandError(f"The grid step {grid_step!r} is not offered: use 1, 2, 3, 5, 6 or 10 degrees.")
    requested, missing = _hands_of(obj, sides)
    if not requested:
        raise NoHandError(f"The armature {obj.name!r} has no {' or '.join(sides)} hand.")
    result = Result(obj.name)
    for side in missing:
        result.messages.append(f"{obj.name}: no {side} hand was found.")
    for n, hand in enumerate(requested):
        if passive is not None:
            hand.passive_model = passive
        if tenodesis is not None:
            hand.tenodesis = bool(tenodesis)
        if step is not None:
            hand.grid_step = step
        why = "rebuild asked" if force else stale_reason(obj, hand)
        if not why:
            result.up_to_date.append(hand.side)
            continue
        if hand.model_id:
            result.messages.append(f"{obj.name} {hand.side}: {why}: rebuilding.")
        share = (lambda f, n=n: progress((n + f) / len(requested))) if progress is not None else None
        try:
            job = building.build_now(obj, hand, progress=share, cache_dir=model_cache)
        except RelaxedHandError as exc:
            if not keep_going:
                raise
            result.failed[hand.side] = str(exc)
            continue
        finally:
            built_hands.forget(obj)  # a rebuilt hand gets a new key; drop decoded copies of the old one
        if job.from_cache:
            result.from_cache.append(hand.side)
        else:
            result.built[hand.side] = job.seconds
        result.messages.append(f"{obj.name} {hand.side}: {hand.status}")
        if hand.last_error:
            result.messages.append(f"{obj.name} {hand.side}: {hand.last_error}")
    for hand in requested:
        if hand.side not in result.failed:
            result.hands[hand.side] = hand_figures(obj, hand, result.built.get(hand.side))
            result.hands[hand.side]["from_cache"] = hand.side in result.from_cache
    if progress is not None:
        progress(1.0)
    result.seconds = time.perf_counter() - t0
    return result


def hand_figures(obj, hand, build_seconds: Optional[float] = None) -> dict:
    """The figures of one built hand (the report entry docs/command-line.md documents).  ``build_seconds``
    is there only for a hand built in this run (None otherwise)."""
    from .blender.common import built_hands

    km, rig_hand, _ = built_hands.built_hand(obj, hand)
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
        "model_bytes": len(hand.model_data),
        "grid": list(km.shape),
        "grid_step_deg": km.step_deg,
        "built": build_seconds is not None,
        "build_seconds": build_seconds,
    }


def bake(armature: Armature, hands: Hands = "both", mode: str = "kinematic", *, frames: Optional[Sequence[int]] = None,
         preroll: Union[int, float, str] = 0, passive: Optional[str] = None, keep_going: bool = False,
         progress: Progress = None, scene=None, model_cache: Optional[str] = None) -> Result:
    """Bake the hands into a copy of the active action (the animator's stays in the file).

    Hands without a usable model are built first (:func:`build`; ``result.built`` says which).
    ``mode``: "kinematic" or "dynamic"; ``frames``: (first, last), inclusive, default the scene's
    range; ``preroll``: dynamic only, frames (24, "24f") or seconds ("1.0s") holding the first
    pose.  Both modes rest the hands on the armature's colliders (:func:`set_colliders`).
    ``progress(fraction)`` is called as the work goes; ``model_cache`` as for :func:`build`.
    """
    import bpy

    from .blender.bake import baking

    t0 = time.perf_counter()
    obj = armature_object(armature)
    scene = scene or bpy.context.scene
    if mode not in baking.MODES:
        raise RelaxedHandError(f"The bake mode {mode!r} is unknown: use 'kinematic' or 'dynamic'.")
    fps = scene.render.fps / scene.render.fps_base
    preroll_s = parse_duration(preroll or 0, fps)
    if mode == "kinematic" and preroll_s > 0:
        raise RelaxedHandError("A pre-roll applies to dynamic bakes only: drop it, or bake with mode 'dynamic'.")
    if frames is not None:
        frames = _frame_pair(frames)
    part = (lambda a, b: (lambda f: progress(a + (b - a) * f))) if progress is not None else (lambda a, b: None)
    built = build(obj, hands, passive=passive, keep_going=keep_going, progress=part(0.0, 0.5), model_cache=model_cache)
    hands_now = [h for h in obj.relaxed_hand.hands if h.side in built.hands]
    result = Result(obj.name, hands=built.hands, built=built.built, from_cache=built.from_cache,
                    up_to_date=built.up_to_date,
                    failed=built.failed, messages=list(built.messages))
    if not hands_now:
        raise RelaxedHandError(f"No hand of {obj.name!r} could be baked: {failures(built.failed)}")
    done = part(0.5 if built.built else 0.0, 1.0)
    report = baking.bake(scene, obj, hands_now, mode, frames, preroll_s, progress=done)
    report["armature"] = obj.name
    report["preroll_seconds"] = preroll_s
    for side, at in report.get("cuts", {}).items():
        result.messages.append(
            f"{obj.name} {side}: the animation cuts at frame(s) {', '.join(map(str, at))} (the forearm jumps "
            "farther than an arm moves in a frame): the simulation restarted there from the relaxed pose")
    result.messages += [f"{obj.name}: {line}" for line in baking.inside_sentences(report)]
    result.bake = report
    result.keys_written = report["keys_written"]
    result.seconds = time.perf_counter() - t0
    return result


def set_colliders(armature: Armature, objects: Sequence) -> list:
    """Make ``objects`` (objects or names; meshes or empties) what the armature's hands rest on
    (stored in the file with the hands; an empty list removes them); returns their names.  Each
    collides as its *Shape* says (Auto: a mesh's convex hull, a flat mesh as a thin box, an
    empty's display shape).  Both modes rest the hands on them, baked and live."""
    from .blender.common import colliders

    return colliders.set_colliders(armature_object(armature), list(objects))


def add_body_colliders(armature: Armature) -> list:
    """Add capsule objects on the character's thighs, hips, torso, head and other arm, parented
    to their bones and sized from the skinned mesh (else the bones' proportions), as the
    armature's colliders (a part that has one keeps it); returns their names."""
    from .blender.contact.body import add_body_colliders as add

    return add(armature_object(armature))


def failures(failed: dict) -> str:
    """Every failed hand in one sentence's tail: "the left hand: why; the right hand: why", or
    "both hands: why" where they failed alike."""
    reasons = list(failed.values())
    if len(failed) == 2 and reasons[0] == reasons[1]:
        return f"both hands: {reasons[0]}"
    return "; ".join(f"the {side} hand: {why}" for side, why in failed.items())


def _frame_pair(frames):
    try:
        a, b = (int(x) for x in frames)
    except (TypeError, ValueError):
        raise RelaxedHandError(f"The frame range {frames!r} is not two frame numbers (first, last).") from None
    if b < a:
        raise RelaxedHandError(f"The frame range {a}:{b} ends before it starts.")
    return a, b


def restore(armature: Armature):
    """Make the animator's original action active again (the baked one stays in the file);
    returns the original action (None when the bake had none)."""
    from .blender.bake import baking

    return baking.restore_original(armature_object(armature))


def live(armature: Armature, hands: Hands = "both", on: bool = True, *, mode: Optional[str] = None) -> list:
    """Turn the live mode of the hands on or off; hands without a usable model are built first.
    ``mode``: "kinematic" (the lookup) or "dynamic" (simulated, cached frame by frame); None
    keeps each hand's.  Returns the sides switched."""
    import bpy

    obj = armature_object(armature)
    sides = parse_sides(hands)
    if mode is not None and mode not in ("kinematic", "dynamic"):
        raise RelaxedHandError(f"The live mode {mode!r} is unknown: use 'kinematic' or 'dynamic'.")
    if on:
        build(obj, sides)
    from .blender.common import built_hands

    switched = []
    for hand in obj.relaxed_hand.hands:
        if hand.side in sides and mode is not None and hand.live_mode != mode.upper():
            hand.live_mode = mode.upper()
        if hand.side in sides and bool(hand.enabled) != bool(on):
            if on:
                built_hands.built_hand(obj, hand)  # a model that cannot be used says why here
            hand.enabled = bool(on)  # the property's update snapshots or restores the pose
            switched.append(hand.side)
    scene = bpy.context.scene
    if scene is not None:
        scene.frame_set(scene.frame_current)
    return switched


__all__ = ["Result", "add_body_colliders", "bake", "build", "detect", "live", "parse_duration", "parse_sides", "restore",
           "set_colliders"]
