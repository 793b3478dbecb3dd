"""The forearm-driven simulation advanced through given forearm poses: what the frame pipeline
(:mod:`..pipeline`) runs for the bakes and the live preview alike.

A state is advanced to the next pose with the forearm's motion between the two interpolated,
on the driven model of :class:`.dynamics.ForearmDrive`, at the fixed internal step.  The
interpolation is a cubic Hermite segment per pose, in position and in the quaternion's
components (normalised): it starts with the velocity the previous segment ended with, so the
drive's targets are continuous in position and velocity from frame to frame (no kick at frame
boundaries), and it ends with the velocity of the parabola through the last three poses (a
second-order estimate that needs no future frame).  What no interpolation knows is the motion
inside a frame: where it changes fast, the pipeline's plan asks for sub-frame readings, and the
state is advanced through them too.
"""

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import SimulationError, TrajectoryError
from ..rotations import matrix_to_quat, quat_to_matrix
from ..steps import run_to_end
from .dynamics import LIMIT_OVERSHOOT_RAD, MAX_SUBSTEPS, ForearmDrive, check_warnings, row_overshoots

# At most this many segments run in one MuJoCo call (their states are kept per step meanwhile).
RUN_SEGMENTS = 48
# A hand with muscles is damped at its tension rounded to this many steps from 0 to 1 (the
# joints' damping is the model's, one value a MuJoCo call; see _damping).
DAMPING_LEVELS = 8


def finer_substeps(substeps, overshoot):
    """The sub-step count to redo a segment at that ran ``substeps`` per step and put a joint
    ``overshoot`` radians past its range: a limit's overshoot falls about in proportion to the
    step (its time constant is tied to it; measured on the fast dance of benchmarks/
    real_characters.py: 2.0-2.5 times per halving), so the count that should bring it within
    LIMIT_OVERSHOOT_RAD, at least twice the last and at most MAX_SUBSTEPS.  Going there at once
    skips the runs at the counts between, which a violent segment would fail anyway."""
    if not math.isfinite(overshoot):
        return MAX_SUBSTEPS  # a diverged run
    ratio = max(float(overshoot) / LIMIT_OVERSHOOT_RAD, 2.0)
    return int(min(MAX_SUBSTEPS, substeps * 2 ** math.ceil(math.log2(ratio) - 1e-9)))


@dataclass(frozen=True)
class SimState:
    """The simulation at one frame: MuJoCo's full state and what the next segment starts from.
    Immutable (a cache keeps them per frame)."""

    time: float
    q: np.ndarray  # (23,) DOF angles, DOF_NAMES order
    qpos: np.ndarray
    qvel: np.ndarray
    position: np.ndarray  # forearm (wrist) position at ``time``, world, metres
    quat: np.ndarray  # forearm orientation (w, x, y, z), hemisphere-continuous along the run
    velocity: np.ndarray  # the segment's end velocity: where the next one starts
    quat_rate: np.ndarray  # d quat / dt likewise
    previous: tuple = None  # (time, position, quat) of the frame before, for the end slopes
    restarted: bool = False  # a (re)start from the static equilibrium, not a continuation
    # MuJoCo's constraint-solver warm start where the state ended a run (else None: zero): a run
    # continued from this state is then the very run continued (live runs split otherwise
    # than a bake's give the bake's frames exactly).
    warmstart: np.ndarray = None
    # The muscles' controls at ``time`` ((46,), see .muscles.activation) where the hand is
    # simulated with its muscles; None: none (no tension).
    activation: np.ndarray = None
    # The colliders' poses at ``time`` ((C, 7): position, quaternion), where the hand has any.
    colliders: np.ndarray = None


@lru_cache(maxsize=64)
def _hermite_basis(n):
    """The cubic Hermite basis at s = k/n, k = 0..n, and its first and second derivatives in
    s: three (n+1, 4) matrices for the coefficients (y0, h d0, y1, h d1).  A frame's n steps
    are evenly spaced, so the basis depends on n only (and a shot has a few n)."""
    s = (np.arange(n + 1) / n)[:, None]
    s2, s3 = s * s, s * s * s
    value = np.hstack([2 * s3 - 3 * s2 + 1, s3 - 2 * s2 + s, -2 * s3 + 3 * s2, s3 - s2])
    slope = np.hstack([6 * s2 - 6 * s, 3 * s2 - 4 * s + 1, -6 * s2 + 6 * s, 3 * s2 - 2 * s])
    curve = np.hstack([12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2])
    for m in (value, slope, curve):
        m.flags.writeable = False
    return value, slope, curve


def _segment_targets(n, h, y0, y1, d0, d1):
    """The drive's targets along K segments of n steps each (durations ``h`` (K,), ends ``y0``,
    ``y1`` and end slopes ``d0``, ``d1`` (K,7): position then quaternion): position, velocity,
    acceleration, unit quaternion (w >= 0), angular velocity and acceleration, each (K, n+1, .)
    at the steps' starts and the end.  One evaluation for all K (a bake's frames of one length
    at once: numpy's per-call cost, not the arithmetic, is what a frame's set-up costs)."""
    value, slope, curve = _hermite_basis(n)
    h = np.asarray(h, dtype=float)
    Y = np.stack([y0, h[:, None] * d0, y1, h[:, None] * d1], axis=1)  # (K,4,7)
    y = value @ Y
    dy = (slope @ Y) / h[:, None, None]
    ddy = (curve @ Y) / (h * h)[:, None, None]
    K = len(h)
    quat, rate = y[..., 3:], dy[..., 3:]
    # Unit, with w >= 0 as matrix_to_quat gives.
    unit = quat * (np.copysign(1.0, quat[..., :1]) / np.sqrt(np.einsum("...i,...i->...", quat, quat))[..., None])
    omega = _omega(quat.reshape(-1, 4), rate.reshape(-1, 4)).reshape(K, n + 1, 3)
    step = (h / n)[:, None]
    alpha = np.empty_like(omega)  # d omega / dt: central differences, one-sided at the ends
    if n > 1:
        alpha[:, 1:-1] = (omega[:, 2:] - omega[:, :-2]) / (2.0 * step[:, :, None])
    alpha[:, 0] = (omega[:, 1] - omega[:, 0]) / step
    alpha[:, -1] = (omega[:, -1] - omega[:, -2]) / step
    return y[..., :3], dy[..., :3], ddy[..., :3], unit, omega, alpha


def _omega(quat, rate):
    """World angular velocity of the normalised quaternion path (rows of quat, d quat/dt)."""
    norm = np.sqrt(np.einsum("ij,ij->i", quat, quat))[:, None]
    n = quat / norm
    nd = (rate - n * np.einsum("ij,ij->i", n, rate)[:, None]) / norm
    w, v = n[:, :1], -n[:, 1:]  # conj(n)
    dw, dv = nd[:, :1], nd[:, 1:]
    # vector part of nd * conj(n); the cross product by components (np.cross costs 60 us a call)
    cross = np.empty_like(dv)
    cross[:, 0] = dv[:, 1] * v[:, 2] - dv[:, 2] * v[:, 1]
    cross[:, 1] = dv[:, 2] * v[:, 0] - dv[:, 0] * v[:, 2]
    cross[:, 2] = dv[:, 0] * v[:, 1] - dv[:, 1] * v[:, 0]
    return 2.0 * (dw * v + w * dv + cross)


def _segments(state, points):
    """The segments from ``state`` through ``points`` ((time, position, rotation), in order):
    [(t0, t1, p0, p1, q0, q1, d0, d1)], the ends (quaternions hemisphere-continuous along the
    run) and end slopes (7,) of each, every point's in one numpy pass."""
    if not points:
        return []
    times = np.array([float(t) for t, _, _ in points])
    P = np.empty((len(points) + 1, 3))
    R = np.empty((len(points), 3, 3))
    P[0] = state.position
    for k, (_, position, rotation) in enumerate(points):
        P[k + 1] = np.asarray(position, dtype=float).reshape(3)
        R[k] = np.asarray(rotation, dtype=float).reshape(3, 3)
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(R))):
        raise TrajectoryError("The forearm's pose is NaN or infinite.")
    T = np.concatenate([[state.time], times])
    back = np.nonzero(~(T[1:] > T[:-1]))[0]
    if len(back):
        k = int(back[0])
        raise TrajectoryError(f"A live step must go forward in time ({T[k]:.4f} s -> {T[k + 1]:.4f} s).")
    C = np.empty((len(points) + 1, 4))
    C[0] = state.quat
    C[1:] = matrix_to_quat(R)
    # Each quaternion on the side of the one before: the signs flip cumulatively.
    flips = np.where(np.einsum("ij,ij->i", C[1:], C[:-1]) < 0, -1.0, 1.0)
    C[1:] *= np.cumprod(flips)[:, None]
    Y = np.concatenate([P, C], axis=1)  # (K+1, 7): the nodes, position then quaternion
    # End slopes: the parabola through the node before, the segment's start and its end (the
    # chord's slope where there is no node before).
    D = np.empty((len(points), 7))
    t0, t1, y0, y1 = T[:-1], T[1:], Y[:-1], Y[1:]
    prev_t = np.empty(len(points))
    prev_y = np.empty_like(y0)
    prev_t[1:], prev_y[1:] = T[:-2], Y[:-2]
    if state.previous is None:  # a placeholder node; the first slope is the chord's below
        prev_t[0], prev_y[0] = t0[0] - 1.0, y0[0]
    else:
        tp, pp, qp = state.previous
        prev_t[0], prev_y[0] = tp, np.concatenate([pp, qp])
    a, b = (t0 - prev_t)[:, None], (t1 - t0)[:, None]
    D[:] = (b / (a * (a + b))) * prev_y - ((a + b) / (a * b)) * y0 + ((2 * b + a) / (b * (a + b))) * y1
    if state.previous is None:
        D[0] = (y1[0] - y0[0]) / (t1[0] - t0[0])
    D0 = np.concatenate([[np.concatenate([state.velocity, state.quat_rate])], D[:-1]])
    return [(float(T[k]), float(T[k + 1]), P[k], P[k + 1], C[k], C[k + 1], D0[k], D[k]) for k in range(len(points))]


class HandSimulator:
    """Advances a tuned hand's driven simulation frame by frame; holds MuJoCo models only."""

    def __init__(self, hand, guess=None, muscles=False, colliders=(), skin=None):
        """``guess(inclination, rotation)``: a relaxed pose near the static equilibrium (a
        :class:`KinematicModel`'s lookup) that a (re)start solves it from, where the hand has
        one rest pose per orientation (the physiological model): a few Newton steps instead of
        a dozen from the set points, the same pose to the solver's tolerance.  The paper's
        model always starts from its set points (its branch depends on where it starts).
        ``muscles``: simulate the hand with its active muscles (:mod:`.muscles`); the points
        advanced through then carry each its muscles' activation, whose set points start from
        ``guess``'s relaxed poses (needed then, whatever the passive model).  ``colliders``:
        :class:`..contact.Collider` s the hand rests on; the points carry their poses.  ``skin``:
        the hand's collision shapes from its skin (:class:`..contact.shapes.ContactShapes`)."""
        self.hand = hand
        self.muscles = bool(muscles)
        self.colliders = tuple(colliders)
        self.skin = skin
        if self.muscles and guess is None:
            raise ValueError("A hand simulated with its muscles needs its relaxed poses (guess).")
        self.relaxed = guess  # the muscles' set points start from the relaxed pose
        self.guess = guess if hand.passive == "physiological" else None
        self._drives = {}
        self.ranges = np.asarray(hand.ranges, dtype=float)
        self._last = None  # the state the drives' MuJoCo data holds now: no restore needed

    def _drive(self, substeps):
        if substeps not in self._drives:
            # A finer drive is the same model and data at a shorter step.
            self._drives[substeps] = ForearmDrive(self.hand, substeps, shared=None if substeps == 1 else self._drive(1),
                                                  muscles=self.muscles, colliders=self.colliders, skin=self.skin)
        return self._drives[substeps]

    def start(self, time, position, rotation, q=None, tension=None, colliders=None):
        """The state at rest in the static equilibrium of this forearm pose (or at ``q``): where a
        bake starting at this frame starts.  ``tension``: (per-DOF tensions (23,), keyed pose
        (23,)) of a hand simulated with its muscles: the equilibrium is then theirs too;
        ``colliders``: (positions (C, 3), rotations (C, 3, 3)) of its colliders there."""
        from ..forearm import gravity_vector, orientation
        from .muscles import activation, tensed_poses
        from .statics import equilibrium

        position, rotation = _checked(position, rotation)
        drive = self._drive(1)
        inc, rot = orientation(rotation)
        act = None
        if self.muscles:
            t, k = (np.zeros(len(self.ranges)), np.asarray(self.hand.set_points)) if tension is None else tension
            act = activation(self.hand, t, k, np.asarray(self.relaxed(inc, rot), dtype=float))[0]
        if q is None:
            G = gravity_vector(inc, rot) * abs(drive.sim.model.opt.gravity[2])
            args, kwargs = self.hand.statics_args()
            q0 = None if self.guess is None else np.asarray(self.guess(inc, rot), dtype=float)
            q = equilibrium(self.hand.tree, G, *args, q0=q0, **kwargs)[0][0]
            if act is not None and np.any(act[:len(q)] > 0.0):
                q = tensed_poses(self.hand, G[None], tension[0][None], tension[1][None], q[None])[0]
        poses = None
        if self.colliders:
            if colliders is None:
                raise ValueError("A hand simulated with colliders needs their poses where it starts.")
            positions, rotations = colliders
            poses = np.concatenate([np.asarray(positions, dtype=float).reshape(-1, 3),
                                    matrix_to_quat(np.asarray(rotations, dtype=float).reshape(-1, 3, 3))], axis=1)
        drive.place(position, rotation, np.zeros(3), np.zeros(3), q, poses)
        settled = bool(self.colliders) and self._settle_in(drive, position, rotation, poses, act)
        qpos, qvel = drive.state()
        q = qpos[drive.sim.qadr].copy()
        state = SimState(float(time), q, qpos, qvel, position, matrix_to_quat(rotation),
                          np.zeros(3), np.zeros(4), None, True, activation=act, colliders=poses)
        # After a settle the data's warm start is the settle's, not this state's: restored first.
        self._last = None if settled else state
        return state

    def _settle_in(self, drive, position, rotation, poses, act):
        """Where the hand at rest is inside a collider, bring the colliders in from where they clear
        it, over SETTLE_IN_S with the forearm held, the hand simulated meanwhile: it comes to rest
        on them as a hand set down does, never pushed out through a thin collider's far side.
        The data holds the settled state afterwards; returns whether it settled the hand."""
        m, d = drive.sim.model, drive.sim.data
        away = clear_poses(m, d, position, poses)
        if away is None:
            return False
        n = max(1, int(round(SETTLE_IN_S / drive.dt)))
        quat = matrix_to_quat(rotation)
        zeros = np.zeros((n + 1, 3))
        controls = drive.controls(np.repeat(np.asarray(position, float)[None], n + 1, 0), zeros, zeros,
                                  np.repeat(np.asarray(rotation, float)[None], n + 1, 0), zeros, zeros,
                                  np.repeat(quat[None], n + 1, 0))
        controls = drive.with_inputs(controls, act, act, away, poses)
        drive.restore(d.qpos.copy(), d.qvel.copy())
        drive.run_states(controls)
        check_warnings(d)
        if not np.all(np.isfinite(d.qpos)):
            raise SimulationError("The hand could not be set down on its colliders (non-finite joint angles).")
        return True

    def advance(self, state, time, position, rotation):
        """The state at ``time`` (after ``state.time``), the forearm at this pose then."""
        return self.advance_points(state, [(time, position, rotation)])[-1]

    def advance_frame(self, state, time, position, rotation, between=()):
        """:meth:`advance` to a frame through the sub-frame readings ``between`` ((time,
        position, rotation), in order) when the motion inside it was read."""
        return self.advance_points(state, [*between, (time, position, rotation)])[-1]

    def advance_points(self, state, points):
        """The states at each of ``points`` ((time, position, rotation), in order), each
        advanced from the one before as :meth:`advance` does; the drive's targets for all of
        them are computed up front (they depend on the forearm's path only), grouped by step
        count, so a bake's frames cost their simulation and little else."""
        return run_to_end(self.advance_points_steps(state, points))

    def advance_points_steps(self, state, points):
        """:meth:`advance_points` as a generator: yields the number of points done after each
        one, returns the states (a bake shows its progress and can stop between frames)."""
        acts = self._activations(state, points)
        damping = self._damping(acts)
        poses = self._collider_poses(state, points)
        segments = _segments(state, [p[:3] for p in points])  # (t0, t1, p0, p1, q0, q1, d0, d1) of each
        drive = self._drive(1)
        steps = [max(1, int(math.ceil((b - a) / drive.dt - 1e-9))) for a, b, *_ in segments]
        controls = [None] * len(segments)
        for n in set(steps):
            ks = [k for k, m in enumerate(steps) if m == n]
            seg = [segments[k] for k in ks]
            targets = _segment_targets(
                n, np.array([b - a for a, b, *_ in seg]),
                np.array([np.concatenate([g[2], g[4]]) for g in seg]), np.array([np.concatenate([g[3], g[5]]) for g in seg]),
                np.array([g[6] for g in seg]), np.array([g[7] for g in seg]))
            batch = drive.controls_many(*targets)
            if self.muscles or self.colliders:
                batch = drive.with_inputs_many(batch, *_stacked(acts, ks), *_stacked(poses, ks))
            for j, k in enumerate(ks):
                controls[k] = batch[j]

        out = []
        k = 0
        limit = RUN_SEGMENTS
        while k < len(segments):
            # Consecutive segments of one step count and length run as one (one rollout call);
            # a segment that flings a joint past its range is redone alone at a finer step, and
            # the run goes on from there.  The segments run after it were run from the coarse
            # state and run again; violent frames come in bursts (a flick spans a few frames),
            # so after one the runs start short and double back to RUN_SEGMENTS.
            j = k + 1
            length = segments[k][1] - segments[k][0]
            while (j < len(segments) and j - k < limit and steps[j] == steps[k]
                   and abs((segments[j][1] - segments[j][0]) - length) <= 1e-12
                   and (damping[j] is None or np.array_equal(damping[j], damping[k]))):
                j += 1
            ran = self._simulate(drive, state, controls[k:j], length / steps[k], damping[k])
            for m, (qpos, qvel, q_end, over, warm) in enumerate(ran):
                t0, t1, p0, p1, c0, c1, d0, d1 = segments[k + m]
                substeps = 1
                while over > LIMIT_OVERSHOOT_RAD and substeps < MAX_SUBSTEPS:
                    # A joint flung past its limit: this segment again at a finer step (see
                    # dynamics), straight at the one that should keep it within the bound.
                    substeps = finer_substeps(substeps, over)
                    finer = self._drive(substeps)
                    n = max(1, int(math.ceil((t1 - t0) / finer.dt - 1e-9)))
                    targets = _segment_targets(n, np.array([t1 - t0]), np.concatenate([p0, c0])[None],
                                               np.concatenate([p1, c1])[None], d0[None], d1[None])
                    fine = finer.with_inputs(finer.controls_many(*targets)[0], acts[k + m], acts[k + m + 1],
                                             poses[k + m], poses[k + m + 1])
                    (qpos, qvel, q_end, over, warm), = self._simulate(finer, state, [fine], (t1 - t0) / n,
                                                                      damping[k + m])
                state = SimState(t1, q_end, qpos, qvel, p1, c1, d1[:3], d1[3:], (t0, p0, c0), False, warm,
                                 activation=acts[k + m + 1], colliders=poses[k + m + 1])
                out.append(state)
                if substeps > 1:
                    self._last = state
                    k += m + 1  # the rest of the run went on from the coarse segment: run it again
                    limit = 1
                    break
                yield len(out)
            else:
                self._last = state  # the data holds the run's last state
                k = j
                limit = min(RUN_SEGMENTS, 2 * limit)
                continue
            yield len(out)
        return out

    def _activations(self, state, points):
        """The muscles' activation at ``state`` and at each of ``points`` (len(points) + 1 rows,
        None each without muscles): a point's fourth item, (per-DOF tensions (23,), keyed pose
        (23,)), made into actuator controls; a point without one (a sub-frame reading) takes
        the activation interpolated in time between its neighbours that have one."""
        if not self.muscles:
            return [None] * (len(points) + 1)
        from .muscles import activation

        start = state.activation if state.activation is not None else np.zeros(2 * len(self.ranges))
        times = np.array([state.time] + [float(p[0]) for p in points])
        known = [0] + [k + 1 for k, p in enumerate(points) if len(p) > 3 and p[3] is not None]
        rows = np.empty((len(known), len(start)))
        rows[0] = start
        if len(known) > 1:
            from ..forearm import orientation

            given = [points[k - 1][3] for k in known[1:]]
            inc, rot = orientation(np.array([points[k - 1][2] for k in known[1:]], dtype=float))
            inc, rot = np.atleast_1d(inc), np.atleast_1d(rot)
            # A model's bound lookup looks many up at once where its model can.
            many = getattr(getattr(self.relaxed, "__self__", None), "lookup_many", None)
            relaxed = many(inc, rot) if many is not None else np.array([self.relaxed(a, b) for a, b in zip(inc, rot)])
            rows[1:] = activation(self.hand, np.array([t for t, _ in given]), np.array([k for _, k in given]), relaxed)
        out = np.empty((len(points) + 1, len(start)))
        for c in range(len(start)):
            out[:, c] = np.interp(times, times[known], rows[:, c])
        return list(out)

    def _collider_poses(self, state, points):
        """The colliders' poses ((C, 7): position, unit quaternion hemisphere-continuous from the
        one before) at ``state`` and at each of ``points`` (None each without colliders): a
        point's fifth item, (positions (C, 3), rotations (C, 3, 3)); a point without one (a
        sub-frame reading) takes them interpolated in time between its neighbours."""
        if not self.colliders:
            return [None] * (len(points) + 1)
        C = len(self.colliders)
        times = np.array([state.time] + [float(p[0]) for p in points])
        known = [0] + [k + 1 for k, p in enumerate(points) if len(p) > 4 and p[4] is not None]
        rows = np.empty((len(known), C, 7))
        rows[0] = state.colliders
        for j, k in enumerate(known[1:], start=1):
            positions, rotations = points[k - 1][4]
            rows[j, :, :3] = positions
            rows[j, :, 3:] = matrix_to_quat(np.asarray(rotations, dtype=float).reshape(C, 3, 3))
        flips = np.where(np.einsum("kci,kci->kc", rows[1:, :, 3:], rows[:-1, :, 3:]) < 0, -1.0, 1.0)
        rows[1:, :, 3:] *= np.cumprod(flips, axis=0)[..., None]
        out = np.empty((len(points) + 1, C, 7))
        for c in range(C):
            for i in range(7):
                out[:, c, i] = np.interp(times, times[known], rows[:, c, i])
        return list(out)

    def _damping(self, acts):
        """Per segment between the activations ``acts``, the joints' damping (23,): the passive
        joint's and the muscles' at the segment's mean tension, rounded to DAMPING_LEVELS steps
        (None each without muscles)."""
        if not self.muscles:
            return [None] * (len(acts) - 1)
        from .muscles import hold_muscles

        passive, active = np.asarray(self.hand.damping, dtype=float), hold_muscles(self.hand).damping
        n = len(self.ranges)
        # In DAMPING_LEVELS steps of tension: the frames of a ramp share a few runs, not one each
        # (a run's damping is the model's, set before it).
        A = np.asarray(acts)[:, :n]
        levels = np.round(0.5 * (A[:-1] + A[1:]) * DAMPING_LEVELS) / DAMPING_LEVELS
        return list(passive + levels * active)

    def _simulate(self, drive, state, controls, step, damping=None):
        """[(qpos, qvel, DOF angles at the end, overshoot, warm start or None)] of consecutive
        segments (``controls``: one (n, 13) array each, all at ``step``, with the joints'
        ``damping`` (23,) where the hand has muscles) run in one go from
        ``state``: the overshoot is how far past its range the deepest joint went in any of the
        segment's steps (every step of the run in one pass), the warm start is the last
        segment's (the data's once the run is done)."""
        if self._last is not state:
            drive.restore(state.qpos, state.qvel, state.warmstart)
        self._last = None
        if damping is not None:
            drive.sim.set_damping(damping)
        qpos_all, qvel_all = drive.run_states(np.concatenate(list(controls)), timestep=step)
        lengths = np.array([len(c) for c in controls])
        ends = np.cumsum(lengths)
        if drive.substeps < MAX_SUBSTEPS and drive.sim.data.warning.number.any():
            # Diverged (MuJoCo reset the run): as a joint flung past its range, the run's first
            # segment again at the finest step, and the rest from there (an arm slammed onto a
            # table at 4 m/s does this at 2 ms).
            return [(qpos_all[e - 1], qvel_all[e - 1], qpos_all[e - 1, drive.sim.qadr], math.inf, None)
                    for e in ends.tolist()]
        check_warnings(drive.sim.data)
        q_all = qpos_all[:, drive.sim.qadr]
        if not np.all(np.isfinite(q_all)):
            raise SimulationError("The live simulation produced non-finite joint angles.")
        lo, hi = self.ranges.T
        overs = np.maximum.reduceat(row_overshoots(q_all, lo, hi), ends - lengths).tolist()
        out = [(qpos_all[e - 1].copy(), qvel_all[e - 1].copy(), q_all[e - 1].copy(), o, None)
               for e, o in zip(ends.tolist(), overs)]
        out[-1] = (*out[-1][:4], drive.sim.data.qacc_warmstart.copy())
        return out


# A hand that starts inside a collider is set down on it over this long (the colliders brought in
# from clear), the forearm held: long enough for a finger pushed up to settle.
SETTLE_IN_S = 0.5


def clear_poses(m, d, wrist, poses):
    """(C, 7) the colliders' poses moved away from the hand until none touches it (a plane along
    its normal, the others from the wrist through their centre), where the hand at rest (the
    data's state) is inside one; else None."""
    import mujoco

    def touching(pose_rows):
        d.mocap_pos[1:] = pose_rows[:, :3]
        d.mocap_quat[1:] = pose_rows[:, 3:]
        mujoco.mj_forward(m, d)
        return min((float(c.dist) for c in d.contact[:d.ncon]), default=1.0) < 0.0

    if not touching(poses):
        return None
    away = poses.copy()
    directions = []
    for c in range(len(poses)):
        geom = m.geom(f"collider_{c}")
        if int(geom.type[0]) == int(mujoco.mjtGeom.mjGEOM_PLANE):
            directions.append(-quat_to_matrix(poses[c, 3:])[:, 2])
        else:
            u = poses[c, :3] - np.asarray(wrist, float)
            directions.append(u / max(float(np.linalg.norm(u)), 1e-9))
    shift = 0.01
    for _ in range(12):
        away[:, :3] = poses[:, :3] + shift * np.array(directions)
        if not touching(away):
            break
        shift *= 2.0
    d.mocap_pos[1:], d.mocap_quat[1:] = away[:, :3], away[:, 3:]
    mujoco.mj_forward(m, d)
    return away


def _stacked(rows, ks):
    """(rows at the starts, rows at the ends) of the segments ``ks``, stacked, or (None, None)."""
    if rows[0] is None:
        return None, None
    return np.array([rows[k] for k in ks]), np.array([rows[k + 1] for k in ks])


def _checked(position, rotation):
    p = np.asarray(position, dtype=float).reshape(3)
    R = np.asarray(rotation, dtype=float).reshape(3, 3)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(R))):
        raise TrajectoryError("The forearm's pose is NaN or infinite.")
    return p, R


__all__ = ["HandSimulator", "SimState", "finer_substeps"]
