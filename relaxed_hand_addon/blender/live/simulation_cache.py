"""The live dynamic mode's simulation caches: per hand, the simulated state at every frame.

Like Blender's own point caches held in memory: a frame already simulated shows at once, the
cache is never saved in the .blend (kept in the session registry, emptied on file load), and it is
invalidated from the first frame that can differ when what drives the simulation changes (the
armature's animation, its constraints and drivers, the hand's model).  Per frame it keeps the
simulation's state, the forearm pose it was simulated with (a cached frame whose forearm now
reads otherwise is stale, whatever changed it) and the frame its run started at (a run starts
at the scene's first frame, or restarts after a jump too far ahead to resimulate).
"""

import hashlib
import math
import threading
from types import MappingProxyType
from dataclasses import dataclass, field

import numpy as np

from ...core.physics.stepping import HandSimulator
from ..session import SESSION, hand_key

# A jump forward at most this far past the last simulated frame resimulates the frames between;
# farther, the hand restarts from rest (2 s at 24 fps settles any swing: Table 1's times are
# under 0.5 s).  The figures behind these constants are in docs/performance.md.
NEAR_FRAMES = 48
# Played on from a simulated frame, this many frames are read from the F-curves and simulated
# in one MuJoCo call, so a frame costs its simulation, as in a bake.
READ_AHEAD_FRAMES = 12
# Once fewer than AHEAD_MARGIN simulated frames are left ahead, the next AHEAD_FRAMES are
# simulated in a thread of their own (:func:`simulate_ahead`): the handler finds them done.
AHEAD_FRAMES = 48
AHEAD_MARGIN = AHEAD_FRAMES // 2
# The left hand starts its runs this many frames sooner than the right, so that no frame pays
# for planning both hands' runs.
AHEAD_STAGGER = MappingProxyType({"left": AHEAD_FRAMES // 4, "right": 0})
# A cached frame whose forearm reads farther than this from what it was simulated with is stale.
POSE_TOLERANCE_M = 1e-5
POSE_TOLERANCE_RAD = 1e-5


@dataclass
class SimulationCache:
    """The simulated frames of one hand (one model, one frame rate)."""

    model_id: str
    fps: float
    sim: HandSimulator
    states: dict = field(default_factory=dict)  # frame -> SimState
    poses: dict = field(default_factory=dict)  # frame -> (position (3,), rotation (3,3)) simulated with
    run_start: dict = field(default_factory=dict)  # frame -> the frame its run started at
    cuts: set = field(default_factory=set)  # frames the run restarted at for a cut in the animation
    note: str = ""  # the last thing worth saying (a restart, a resimulation, an invalidation)
    animation: dict = None  # the armature's animation fingerprint the frames were simulated with
    generation: int = 0  # counts invalidations: frames simulated before one are not stored after it
    ahead: object = None  # the :class:`Ahead` frames being simulated in the background, or None
    # The simulation the background runs use, one run at a time (a run starts only once the one
    # before was collected), never the main thread's: made once, so a run sets up no MuJoCo data.
    ahead_sim: object = None
    ahead_margin: int = AHEAD_MARGIN  # a run ahead starts once fewer frames than this are left
    contact_key: tuple = None  # the static colliders the frames were simulated with (None: none)
    contact_poses: tuple = None  # their (positions (C,3), rotations (C,3,3)), world
    said_inside: bool = False  # the note said once that the forearm puts the wrist inside one

    def wait(self):
        """Wait for the run ahead, if one is going."""
        if self.ahead is not None:
            self.ahead.thread.join()

    def close(self):
        """Stop using the cache: no run outlives it (file load, unregister, a new model)."""
        self.wait()

    def keyed_angles(self, model_id, start, end, frames, positions, rotations, muscles=False):
        """(K, 23) DOF angles at the whole ``frames`` (K,) when this cache holds every frame of
        ``start``..``end`` for the model ``model_id``, in one run from ``start``, each simulated
        with the forearm pose given ((K, 3) positions, (K, 3, 3) rotations), and with the hand's
        muscles or without them as ``muscles`` says; else None.  What a bake writes instead of
        simulating again: exactly what the preview showed."""
        collect(self)  # frames being simulated ahead count once done
        if model_id != self.model_id or not self.complete(start, end) or self.sim.muscles != muscles:
            return None
        if not all(self.matches(int(f), positions[k], rotations[k]) for k, f in enumerate(frames)):
            return None
        return np.array([self.states[int(f)].q for f in frames])

    def time(self, frame):
        return frame / self.fps

    def invalidate_from(self, frame):
        """Forget every frame from ``frame`` on (and what is being simulated ahead)."""
        self.generation += 1
        for f in [f for f in self.states if f >= frame]:
            del self.states[f]
            self.poses.pop(f, None)
            self.run_start.pop(f, None)
        self.cuts = {f for f in self.cuts if f < frame}

    def last_before(self, frame):
        """The latest simulated frame before ``frame`` (None if none)."""
        earlier = [f for f in self.states if f < frame]
        return max(earlier) if earlier else None

    def ranges(self):
        """The simulated frames as (first, last) runs of consecutive frames."""
        out = []
        for f in sorted(self.states):
            if out and f == out[-1][1] + 1 and self.run_start[f] == self.run_start[out[-1][1]]:
                out[-1][1] = f
            else:
                out.append([f, f])
        return [tuple(r) for r in out]

    def complete(self, start, end):
        """Every frame start..end simulated, in one run that began at ``start``."""
        return all(self.run_start.get(f) == start for f in range(start, end + 1))

    def matches(self, frame, position, rotation):
        old = self.poses.get(frame)
        if old is None:
            return False
        return (float(np.max(np.abs(old[0] - position))) <= POSE_TOLERANCE_M
                and float(np.max(np.abs(old[1] - rotation))) <= POSE_TOLERANCE_RAD)

    def record(self, frame, state, position, rotation, run_start):
        self.states[frame] = state
        self.poses[frame] = (np.array(position, dtype=float), np.array(rotation, dtype=float))
        self.run_start[frame] = run_start


@dataclass
class Ahead:
    """Frames simulated in a worker thread from a cached state; stored by :func:`collect`, on the
    main thread, only if nothing was invalidated meanwhile."""

    frames: list  # the frames, in order (the run returns one state each)
    poses: dict  # frame -> (position, rotation) simulated with
    run_start: int
    start: object  # the SimState the run starts from (the cached state of frames[0] - 1)
    generation: int
    thread: threading.Thread = None
    outcome: dict = field(default_factory=dict)  # "states" or "error"


def simulate_ahead(cache, plan, track, between, finish=None):
    """Simulate the window ``plan`` was made for (``track``: consecutive frames after a cached
    frame, in one run and with no cut; ``between``: its sub-frame readings) in a worker thread
    from the cached state before it.  MuJoCo leaves Python's lock free while it steps, so the
    simulation runs beside Blender's playback.  The run has a simulation of its own (its own
    MuJoCo data, from the hand's compiled model): nothing it touches is the main thread's, which
    may go on simulating the hand meanwhile.  Successive runs share that simulation: where one
    starts from the state the one before ended with, its MuJoCo data holds it already.
    ``finish(angles)``: called in the thread with the frames' DOF angles (F, 23) once simulated;
    what it returns goes to :func:`collect`'s ``keep`` (a failure there only loses it)."""
    from ...core.pipeline import simulate_plan

    frames = list(plan.frames)
    start = cache.states[frames[0] - 1]
    poses = {f: track.pose(k) for k, f in enumerate(frames)}
    job = Ahead(frames, poses, cache.run_start[frames[0] - 1], start, cache.generation)
    if cache.ahead_sim is None:
        cache.ahead_sim = HandSimulator(cache.sim.hand, cache.sim.relaxed, muscles=cache.sim.muscles,
                                        colliders=cache.sim.colliders)
    sim = cache.ahead_sim

    def work():
        try:
            job.outcome["states"] = simulate_plan(sim, plan, track, between, state=start)
        except Exception as exc:  # the main thread simulates those frames itself and reports it
            job.outcome["error"] = exc
            return
        if finish is not None:
            try:
                job.outcome["finished"] = finish(np.array([s.q for s in job.outcome["states"]]))
            except Exception:  # only an optimisation is lost: the frames are posed when shown
                pass

    job.thread = threading.Thread(target=work, daemon=True, name="relaxed_hand_live_ahead")
    cache.ahead = job
    job.thread.start()


def collect(cache, wait=True, keep=None):
    """Store the frames simulated ahead once their thread is done (``wait``: wait for it).
    Dropped if the cache was invalidated meanwhile or the run failed (the frames are then
    simulated when reached, and a failure reported then).  ``keep(frames, states, finished)``
    is then called with what the run's ``finish`` made, if it made something."""
    job = cache.ahead
    if job is None or (not wait and job.thread.is_alive()):
        return
    job.thread.join()
    cache.ahead = None
    states = job.outcome.get("states")
    if states is None or job.generation != cache.generation or cache.states.get(job.frames[0] - 1) is not job.start:
        return
    for frame, state in zip(job.frames, states):
        cache.record(frame, state, *job.poses[frame], job.run_start)
    if keep is not None and job.outcome.get("finished") is not None:
        keep(job.frames, states, job.outcome["finished"])


def cache_for(obj, hand, km, fps, muscles=False, contact=None):
    """The hand's cache (a new, empty one when the model, the frame rate, whether the hand is
    simulated with its muscles (under tension) or the colliders it rests on changed).
    ``contact``: (key, colliders, poses, skin) of the static colliders, or None."""
    key = hand_key(obj, hand.side)
    cache = SESSION.simulations.get(key)
    contact_key = contact[0] if contact is not None else None
    if (cache is None or cache.model_id != hand.model_id or not math.isclose(cache.fps, fps)
            or cache.sim.muscles != muscles or cache.contact_key != contact_key):
        if cache is not None:
            cache.close()  # no run outlives its cache
        sim = HandSimulator(km.hand, km.lookup, muscles=muscles, colliders=contact[1] if contact is not None else (),
                            skin=contact[3] if contact is not None else None)
        cache = SimulationCache(hand.model_id, float(fps), sim, ahead_margin=AHEAD_MARGIN + AHEAD_STAGGER.get(hand.side, 0),
                                contact_key=contact_key)
        if key in SESSION.simulations:
            cache.note = "The model, the frame rate, the hand's tension or its colliders changed: simulating again."
        SESSION.simulations[key] = cache
    return cache


def existing(obj, hand):
    """The hand's cache if there is one (never creates: for drawing and baking)."""
    cache = SESSION.simulations.get(hand_key(obj, hand.side))
    return cache if cache is not None and cache.model_id == hand.model_id else None


def clear(obj=None, side=None):
    """Forget the caches of one hand, one armature, or all (their runs ahead waited for)."""
    SESSION.close_simulations(None if obj is None else obj.session_uid, side)


def caches_of(obj):
    """{side: cache} of an armature's hands."""
    uid = obj.session_uid
    return {side: c for (owner, side), c in SESSION.simulations.items() if owner == uid}


# --- what the simulation depends on, and the first frame a change can reach -----------------


def _curve_keys(fc):
    """(keyframes, 6) co and handles of an F-curve, and its mute and modifier count (a change
    of interpolation alone is caught when a cached frame's forearm reads otherwise)."""
    n = len(fc.keyframe_points)
    columns = []
    for name in ("co", "handle_left", "handle_right"):
        values = np.empty(n * 2)
        fc.keyframe_points.foreach_get(name, values)
        columns.append(values.reshape(n, 2))
    return np.concatenate(columns, axis=1), (bool(fc.mute), len(fc.modifiers))


def animation_fingerprint(obj, hand_bones, curves=True):
    """What drives the forearm: per F-curve of the active action (the hand bones' own channels
    left out: the simulation does not read them) its keys (``curves``: else none), and one hash
    of the rest (NLA strips, drivers, constraints, the object's parent)."""
    from ..common.anim_compat import action_fcurves

    ad = obj.animation_data
    keys = {}
    if curves and ad is not None and ad.action is not None:
        for fc in action_fcurves(ad.action):
            bone = fc.data_path.split('"')[1] if fc.data_path.startswith("pose.bones[") else None
            if bone in hand_bones:
                continue
            keys[(fc.data_path, fc.array_index)] = _curve_keys(fc)
    rest = []
    if ad is not None:
        rest.append(("action", ad.action.name if ad.action else ""))
        for track in ad.nla_tracks:
            for strip in track.strips:
                rest.append((track.name, strip.name, strip.frame_start, strip.frame_end, strip.mute, strip.influence,
                             strip.action.name if strip.action else ""))
        for d in ad.drivers:
            rest.append(("driver", d.data_path, d.array_index, d.driver.expression, d.mute))
    for pb in obj.pose.bones:
        for c in pb.constraints:
            rest.append((pb.name, c.name, c.type, c.mute, round(c.influence, 6),
                         getattr(getattr(c, "target", None), "name", ""), getattr(c, "subtarget", "")))
    rest.append(("parent", obj.parent.name if obj.parent else "", obj.parent_bone))
    other = hashlib.sha1(repr(rest).encode()).hexdigest()
    return {"curves": keys, "other": other}


def first_changed_frame(old, new):
    """The first frame whose forearm motion can differ between two fingerprints (None: none;
    -inf: all)."""
    if old is None or old["other"] != new["other"] or set(old["curves"]) != set(new["curves"]):
        return -math.inf
    first = math.inf
    for key, (keys, extra) in new["curves"].items():
        old_keys, old_extra = old["curves"][key]
        if old_extra != extra or old_keys.shape != keys.shape:
            return -math.inf
        changed = np.nonzero(np.any(old_keys != keys, axis=1))[0]
        if len(changed):
            i = int(changed[0])
            # Moving key i reshapes the curve from key i-1 on, and automatic handles of its
            # neighbours reach one key further.
            j = i - 2
            frame = -math.inf if j < 0 else min(old_keys[j, 0], keys[j, 0])
            first = min(first, frame)
    return None if first == math.inf else first
