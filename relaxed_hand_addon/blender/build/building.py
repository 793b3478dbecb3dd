"""Building a hand's model from its rig: measure (Blender data) then tune and sample (core).

Split in two so the heavy part runs without touching Blender data: ``new_job``
reads the rig on the main thread; ``compute`` is pure core (it can run in a
worker thread and be cancelled); ``save_model`` writes the result.  Nothing in the
file changes until ``save_model``.
"""

import time
from dataclasses import dataclass

from ..common import armature
from ..common import model_store
from ... import core
from ...core.errors import RelaxedHandError
from ..common.hand_props import mapping_from_props, mapping_to_props, set_points_rad


class Cancelled(Exception):
    """The user pressed Esc (or the caller asked to stop)."""


@dataclass
class BuildJob:
    object_name: str
    side: str
    rig_hand: object
    set_points: list
    scales: dict
    grid_step: float = 2.0
    passive: str = "physiological"
    tenodesis: bool = True
    result: object = None
    seconds: float = 0.0
    cache_dir: str = None  # a folder of built models (core.build_cache) to load from and add to
    from_cache: bool = False
    cache_note: str = ""


def detect_into(obj):
    """Fill ``obj.relaxed_hand.hands`` from detection, keeping the settings of known sides.

    Returns the list of HandMappings found; raises RelaxedHandError if none.
    """
    mappings = armature.find_hands(obj)
    if not mappings:
        raise RelaxedHandError(
            f"No hand was found in the armature {obj.name!r}: no bones named like a hand with fingers, "
            "and no bone with three or more finger-like chains; map the bones by hand in the panel."
        )
    settings = obj.relaxed_hand
    by_side = {h.side: h for h in settings.hands}
    for m in mappings:
        hand = by_side.get(m.side)
        if hand is None:
            hand = settings.hands.add()
            hand.side = m.side
            by_side[m.side] = hand
        if not hand.manual_mapping:
            mapping_to_props(hand, m)
    return mappings


def new_job(obj, hand):
    """Read the rig for one hand (main thread)."""
    if obj.library is not None and obj.override_library is None:
        raise RelaxedHandError(
            f"The armature {obj.name!r} is linked from {obj.library.filepath!r} and cannot be changed; "
            "make a library override first."
        )
    if not hand.bone_hand or not hand.bone_forearm:
        raise RelaxedHandError(f"The {hand.side} hand has no forearm or hand bone mapped.")
    rig_hand = armature.measure_hand(obj, mapping_from_props(hand))
    scales = {"wrist": hand.stiffness_wrist, "thumb": hand.stiffness_thumb, "fingers": hand.stiffness_fingers}
    return BuildJob(obj.name, hand.side, rig_hand, set_points_rad(hand), scales, float(hand.grid_step),
                    hand.passive_model, bool(hand.tenodesis))


def compute(job, progress=None, cancelled=None):
    """Tune and sample (pure core: ``core.build``).  ``cancelled()`` true -> raises Cancelled."""
    t0 = time.perf_counter()

    def step(fraction):
        if cancelled is not None and cancelled():
            raise Cancelled()
        if progress is not None:
            progress(fraction)

    step(0.0)
    cache_key = None
    if job.cache_dir:
        from ...core import build_cache
        from ...version import __version__

        cache_key = build_cache.key(job.rig_hand.geometry, job.set_points, job.scales, job.grid_step, job.passive,
                                    job.tenodesis, __version__)
        km = build_cache.load(job.cache_dir, cache_key)
        if km is not None:
            job.result, job.from_cache = km, True
            job.seconds = time.perf_counter() - t0
            return job
    km = core.build(job.rig_hand.geometry, set_points=job.set_points, passive=job.passive, tenodesis=job.tenodesis,
                    stiffness_scale=job.scales, rotation_step_deg=job.grid_step,
                    progress=lambda f: step(0.1 + 0.9 * f))
    job.result = km
    job.seconds = time.perf_counter() - t0
    if cache_key is not None:
        try:
            build_cache.store(job.cache_dir, cache_key, km)
        except OSError as exc:
            job.cache_note = f"The model could not be added to the model cache {job.cache_dir} ({exc.strerror})."
    return job


def ik_warning(obj, mapping):
    """A sentence if a Rigify-style IK/FK switch above the forearm is not fully FK."""
    suffix = mapping.forearm[-2:].lower()  # ".l" / ".r" on Rigify rigs
    for pb in obj.pose.bones:
        if "IK_FK" in pb.keys() and pb.name.lower().endswith(suffix):
            try:
                value = float(pb["IK_FK"])
            except (TypeError, ValueError):
                continue
            if value < 1.0:
                return (f"the arm is in IK mode ({pb.name} IK_FK = {value:g}): Relaxed Hand drives the FK controls, "
                        "so set IK_FK to 1 for them to show")
    return ""


def model_label(tuned):
    """How a tuned hand's joints are modelled, in a few words ("physiological, tenodesis")."""
    if tuned.passive == "physiological":
        return ("physiological" + (", tenodesis" if tuned.tenodesis else "")
                + (", its earlier staircase springs (rebuild for the cubic ones)" if tuned.spring_law == "staircase"
                   else ""))
    return "paper 2006"


def settings_differ(hand, tuned):
    """A sentence if the hand's passive-model settings are not those its stored model was built with."""
    wanted = hand.passive_model, hand.passive_model == "physiological" and bool(hand.tenodesis)
    have = tuned.passive, tuned.passive == "physiological" and bool(tuned.tenodesis)
    if wanted == have:
        return ""
    return f"The stored model is {model_label(tuned)}; rebuild to apply the passive-model settings."


def save_model(obj, hand, job):
    """Write a computed model into the hand's properties."""
    km = job.result
    blob = model_store.encode(km)
    hand.model_data = blob  # sets hand.model_id too
    model_store.prime(blob, hand.model_id)
    hand.model_fingerprint = model_store.fingerprint(job.rig_hand)
    skipped = job.rig_hand.mapping.skipped
    n_i, n_r = km.shape
    made = (f"from the model cache (built in {km.build_seconds:.1f} s)" if job.from_cache
            else f"in {job.seconds:.1f} s")
    hand.status = (
        f"Built for {job.rig_hand.mapping.hand} ({len(job.rig_hand.mapping.bones())} bones), "
        f"{model_label(km.hand)}, grid {n_i}x{n_r} at {km.step_deg:g} deg, {made}"
        + (f"; skipped: {', '.join(skipped)}" if skipped else "")
    )
    warning = ik_warning(obj, job.rig_hand.mapping)
    sentences = ([warning[0].upper() + warning[1:] + "."] if warning else []) + list(job.rig_hand.notes)
    sentences += [job.cache_note] if job.cache_note else []
    hand.last_error = " ".join(sentences)


def build_now(obj, hand, progress=None, cache_dir=None):
    """Synchronous build of one hand (scripts, command line, tests); with ``cache_dir``, a model
    built before from the same inputs is loaded from there instead (and a new one added)."""
    job = new_job(obj, hand)
    job.cache_dir = cache_dir
    compute(job, progress=progress)
    save_model(obj, hand, job)
    return job
