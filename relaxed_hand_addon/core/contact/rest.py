"""The kinematic mode's rest on colliders: where the looked-up pose would put the hand into a
collider, the hand settles onto it, in the static equilibrium of its passive joints, gravity and
the contacts, followed from frame to frame.

The rest is the hand's MuJoCo model with its colliders (the dynamic mode's capsules, palm, limits
and contacts) on a forearm that is a mocap body, so the arm's motion carries the hand without
inertia (no swing), run with every joint damped REST_DAMPING_FACTOR times its own damping and
pushed at each frame by the torque that makes the frame's kinematic pose (the lookup's, or the
tensed pose) an exact equilibrium, and by the damping times the pose's own rate of change.
Away from the colliders the hand is that pose; a contact deflects it, the deflection is carried
from frame to frame, and held still the hand comes to the static rest.  Continuous in time: a
hand coming down presses gradually into its rest, and where the static rest itself has no
continuous path the change is spread over frames, never a jump.

The rest is frictionless: with friction a hand pressed onto a table curls its fingers under and
creeps open for seconds; frictionless it lies flat and is still (docs/contact.md has the figures).

Frames where no collider is within reach of the hand (the wrist farther from every collider
than the hand is long) are the kinematic pose itself, exactly, at no cost; a stretch of frames in
reach starts from the kinematic pose at the frame before it and ends where the hand has let go
of its deflection.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional

import mujoco
import numpy as np

from ..errors import SimulationError
from ..hand import mjcf
from ..physics.dynamics import check_warnings
from ..rotations import matrix_to_quat, quat_to_matrix
from .colliders import signed_distances
from .measure import bone_axis_points

# A stretch in reach goes on after the colliders are out of reach until the hand's deflection is
# below this (radians): it then ends on the kinematic pose without a visible step.
LET_GO_RAD = math.radians(0.01)
# How far beyond the hand's own length a collider counts as within reach (metres): the hand's
# capsules' radius, the lookup's curl and a frame's motion at a brisk speed.
REACH_MARGIN_M = 0.05
# The rest's damping over the hand's own (at least critical per joint): where the static rest has
# no continuous path (a thumb snapping through straight) it spreads the change over frames.
REST_DAMPING_FACTOR = 4.0
# The rest's step, three times the dynamic mode's: a hand this damped rests as it does at 2 ms.
REST_STEP_S = 0.006
# The most any part of the hand is carried a step by the forearm or a collider (metres): faster,
# a frame takes more, shorter steps.
REST_MOVE_M = 0.002
# A stretch that starts inside a collider (a shot's first frame) is set down on it over this long,
# as the dynamic mode's hand is (shorter, it is still inside at the first frame).
SET_DOWN_S = 0.5
# Most frames one MuJoCo call advances (its per-step states are kept meanwhile).
CHUNK_FRAMES = 48


@dataclass(frozen=True)
class RestFrame:
    """One frame of a rest, what the next frame continues from: its time, forearm pose,
    kinematic pose (23,), muscles' controls (46,), colliders' poses (C, 7), whether a collider was
    within reach at this frame, and the rest's MuJoCo state (qpos, qvel) there, None where the frame was not
    rested; ``q`` the angles shown (the kinematic pose where not rested)."""

    time: float
    position: np.ndarray
    rotation: np.ndarray
    target: np.ndarray
    act: np.ndarray
    rows: np.ndarray
    near: bool
    state: Optional[tuple]
    q: np.ndarray


@dataclass(frozen=True)
class RestResult:
    """The rest of a track: ``angles`` (N, 23) the hand's DOF angles at each frame; ``rested``
    (N,) bools, the frames the rest was solved at (the others are the kinematic pose);
    ``frames`` the :class:`RestFrame` of each, for a window that continues from one."""

    angles: np.ndarray
    rested: np.ndarray
    frames: tuple = ()


def hand_reach(hand) -> float:
    """How far from the wrist any part of the hand can be (metres): its longest chain of bone
    axes outstretched, its thickest capsule and REACH_MARGIN_M."""
    cached = hand.__dict__.get("_reach")
    if cached is None:
        points = bone_axis_points(hand, np.zeros((1, len(hand.ranges))), np.zeros((1, 3)), np.eye(3)[None])[0]
        radius = max(b.geom[2] if b.geom[0] == "capsule" else float(np.max(b.geom[2]))
                     for b in mjcf.body_layout(hand.geometry) if b.geom is not None)
        cached = float(np.max(np.linalg.norm(points, axis=1))) + radius + REACH_MARGIN_M
        object.__setattr__(hand, "_reach", cached)
    return cached


def in_reach(hand, positions: np.ndarray, colliders, own: bool = False) -> np.ndarray:
    """(N,) bools: the frames where some collider (:class:`.ColliderTrack` s) is within the hand's
    reach of the wrist (``positions`` (N, 3)), at that frame or the one before (the forearm's
    motion between them is followed); ``own``: at that frame alone."""
    n = len(positions)
    near = np.zeros(n, dtype=bool)
    reach = hand_reach(hand)
    wrists = np.asarray(positions, dtype=float).reshape(n, 1, 3)
    for track in colliders:
        near |= signed_distances(track.collider, track.positions, track.rotations, wrists)[:, 0] < reach
    if not own:
        near[1:] |= near[:-1].copy()
    return near


class ContactRest:
    """The quasi-static hand of one hand and collider set (its model compiled once): solves the
    rest of tracks or stretches of them (see the module doc).  The forearm is a mocap body, so
    the arm's motion carries the hand without inertia: no swing, as the kinematic mode promises."""

    CONTROL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS
                       | mujoco.mjtState.mjSTATE_MOCAP_QUAT)
    STATE_SPEC = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)

    def __init__(self, hand, colliders, skin=None):
        """``colliders``: the :class:`.Collider` s, in the order of a track's collider tracks;
        ``skin``: the hand's collision shapes from its skin (:class:`.shapes.ContactShapes`)."""
        from ..physics.dynamics import HandSim

        if not colliders:
            raise ValueError("A contact rest needs at least one collider.")
        self.hand = hand
        self.colliders = tuple(colliders)
        self.skin = skin
        self.sim = HandSim(hand, forearm="mocap", model=rest_model(hand, self.colliders, skin))
        self.n_dof = len(hand.ranges)
        self.nmocap = 1 + len(self.colliders)
        self.dt = REST_STEP_S
        m = self.sim.model
        # MuJoCo's discrete integrator solves the constraints and the implicit damping in one metric
        # (M + h D): contacts and limits hold against damping this heavy (Euler's solves them in M).
        m.opt.integrator = mujoco.mjtIntegrator.mjINT_DISCRETE
        m.opt.timestep = self.dt
        m, d = self.sim.model, self.sim.data
        # Each joint damped REST_DAMPING_RATIO times critically, about its passive stiffness and the
        # inertia it carries with the hand straight.
        mujoco.mj_forward(m, d)
        full = np.zeros((m.nv, m.nv))
        mujoco.mj_fullM(m, d, full)
        inertia = np.diag(full)[self.sim.vadr]
        stiffness = np.asarray(hand.stiffness, dtype=float)
        self.damping = np.maximum(2.0 * np.sqrt(stiffness * inertia), REST_DAMPING_FACTOR * np.asarray(hand.damping, dtype=float))
        # Frictionless (see the module doc): the colliders' contacts have one dimension, the normal.
        for c in range(len(self.colliders)):
            m.geom_condim[m.geom(f"collider_{c}").id] = 1
        self.sim.set_damping(self.damping)
        self._nstate = mujoco.mj_stateSize(m, self.STATE_SPEC)
        self._runner = None

    def place(self, position, rotation, q, colliders):
        """The hand at DOF angles ``q`` (at rest), the forearm at a pose, the colliders' poses
        ((C, 7): position, quaternion)."""
        m, d = self.sim.model, self.sim.data
        mujoco.mj_resetData(m, d)
        d.mocap_pos[0], d.mocap_quat[0] = position, matrix_to_quat(rotation)
        d.mocap_pos[1:], d.mocap_quat[1:] = colliders[:, :3], colliders[:, 3:]
        d.qpos[self.sim.qadr] = q
        mujoco.mj_forward(m, d)

    def state(self):
        """The full state (qpos, qvel) as copies."""
        return self.sim.data.qpos.copy(), self.sim.data.qvel.copy()

    def _balance(self, positions, quats, targets, act):
        """(N, 23) the joint torques that hold each frame's ``targets`` in equilibrium at its
        forearm pose (``quats`` (N, 4) its orientations): MuJoCo's own gravity and passive forces
        there, with the muscles' controls ``act`` (N, 46), so the rest is exactly the kinematic pose
        wherever nothing touches."""
        m, d, sim = self.sim.model, self.sim.data, self.sim
        out = np.empty((len(targets), self.n_dof))
        far = np.zeros((self.nmocap - 1, 7))
        far[:, 2], far[:, 3] = 1e6, 1.0  # the colliders away: no contact in the balance
        mujoco.mj_resetData(m, d)
        d.mocap_pos[1:], d.mocap_quat[1:] = far[:, :3], far[:, 3:]
        for k in range(len(targets)):
            d.mocap_pos[0], d.mocap_quat[0] = positions[k], quats[k]
            d.qpos[sim.qadr] = targets[k]
            d.ctrl[:] = act[k]
            mujoco.mj_forward(m, d)
            # The limits' force left out: a kinematic pose is inside its ranges.
            force = (d.qfrc_passive + d.qfrc_actuator - d.qfrc_bias)[sim.vadr]
            if sim._k_lim is not None:
                sim.apply_penalty()
                force = force + d.qfrc_applied[sim.vadr]
            out[k] = -force
        return out

    def solve(self, times, positions, rotations, targets, act, collider_rows, start_state=None):
        """Rest through consecutive frames: ``times`` (N,), the forearm's ``positions`` (N, 3) and
        ``rotations`` (N, 3, 3), the kinematic poses ``targets`` (N, 23), the muscles' controls
        ``act`` (N, 46) (zeros for a relaxed hand), the colliders' poses ``collider_rows`` (N, C,
        7).  With ``start_state`` (qpos, qvel) the state at the frame before the first (row 0's
        inputs are then that frame's); without, the first frame starts at its kinematic pose,
        set down on the colliders first where it is inside one.  Returns ((N, 23) the angles at each
        frame, [(qpos, qvel)] the state at each)."""
        m, d, sim = self.sim.model, self.sim.data, self.sim
        quats = matrix_to_quat(np.asarray(rotations, dtype=float).reshape(-1, 3, 3))
        bias = self._balance(positions, quats, targets, act)
        n = len(times)
        out = np.empty((n, self.n_dof))
        if start_state is None:
            self._set_down(positions[0], quats[0], targets[0], act[0], bias[0], collider_rows[0])
        else:
            mujoco.mj_resetData(m, d)
            d.qpos[:], d.qvel[:] = start_state
            mujoco.mj_forward(m, d)
        out[0] = d.qpos[sim.qadr]
        states = [self.state()]
        steps, step = self._steps(times, positions, rotations, collider_rows)
        for a in range(1, n, CHUNK_FRAMES):
            b = min(n, a + CHUNK_FRAMES)
            k = a
            while k < b:  # frames of one step at once (at a constant frame rate and speed, all)
                e = k
                while e + 1 < b and steps[e + 1] == steps[k] and step[e + 1] == step[k]:
                    e += 1
                rows = slice(k - 1, e + 1)
                qpos, qvel = self._run(self._controls(times[rows], positions[rows], quats[rows], targets[rows], act[rows],
                                                      bias[rows], collider_rows[rows], steps[k]), step[k])
                last = np.arange(1, e - k + 2) * steps[k] - 1
                out[k:e + 1] = qpos[last][:, sim.qadr]
                states += [(qpos[j].copy(), qvel[j].copy()) for j in last]
                k = e + 1
        return out, states

    def _steps(self, times, positions, rotations, collider_rows):
        """Per frame (row k from row k - 1; row 0 unused) the step count and the step: REST_STEP_S
        steps, more and shorter where the forearm or a collider moves a part of the hand more than
        REST_MOVE_M a step (an arm slammed onto a table: a teleported forearm pushes the hand
        through in one step what a contact cannot push back)."""
        times = np.asarray(times, dtype=float)
        n = len(times)
        span = np.maximum(np.diff(times), 1e-9)
        reach = hand_reach(self.hand)
        moves = np.linalg.norm(np.diff(np.asarray(positions, dtype=float).reshape(n, 3), axis=0), axis=1)
        R = np.asarray(rotations, dtype=float).reshape(n, 3, 3)
        turn = np.einsum("kij,kij->k", R[1:], R[:-1])
        moves = moves + reach * np.arccos(np.clip(0.5 * (turn - 1.0), -1.0, 1.0))
        rows = np.asarray(collider_rows, dtype=float)
        if rows.size:
            shift = np.linalg.norm(np.diff(rows[..., :3], axis=0), axis=-1).max(axis=1)
            q = np.abs(np.einsum("kci,kci->kc", rows[1:, :, 3:], rows[:-1, :, 3:])).min(axis=1)
            moves = moves + shift + reach * 2.0 * np.arccos(np.clip(q, -1.0, 1.0))
        base = np.maximum(1, np.ceil(span / self.dt - 1e-9)).astype(int)
        fast = np.ceil(moves / REST_MOVE_M - 1e-9).astype(int)
        steps = np.concatenate([[1], np.maximum(base, fast)])
        step = np.concatenate([[self.dt], np.where(fast > base, span / np.maximum(fast, 1), self.dt)])
        return steps.tolist(), step.tolist()

    def _set_down(self, position, quat, target, act, bias, colliders):
        """Start at the kinematic pose ``target``; where it is inside a collider, bring the
        colliders in from where they clear the hand over SET_DOWN_S (the forearm held), as the
        dynamic mode sets a hand down: pushed out at once, a finger through a thin collider would
        come out on its far side."""
        from ..physics.stepping import clear_poses

        rotation = quat_to_matrix(quat)
        self.place(position, rotation, target, colliders)
        away = clear_poses(self.sim.model, self.sim.data, position, colliders)
        if away is None:
            return
        self.place(position, rotation, target, away)
        steps = max(1, int(round(SET_DOWN_S / self.dt)))
        two = lambda a, b: np.stack([a, b])  # noqa: E731
        self._run(self._controls(np.array([0.0, SET_DOWN_S]), two(position, position), two(quat, quat),
                                 two(target, target), two(act, act), two(bias, bias), two(away, colliders), steps))

    def _run(self, controls, step=None):
        """(qpos (n, nq), qvel (n, nv)) after each of the n steps of ``controls`` (each ``step``
        long, default REST_STEP_S); the data holds the last."""
        m, d, sim = self.sim.model, self.sim.data, self.sim
        m.opt.timestep = self.dt if step is None else step
        n = len(controls)
        if sim._k_lim is not None:  # the paper's penalty limits: torques read per step
            qpos, qvel = np.empty((n, m.nq)), np.empty((n, m.nv))
            nu, nm = m.nu, self.nmocap
            for k in range(n):
                d.ctrl[:] = controls[k, :nu]
                d.mocap_pos[:] = controls[k, nu:nu + 3 * nm].reshape(nm, 3)
                d.mocap_quat[:] = controls[k, nu + 3 * nm:].reshape(nm, 4)
                sim.apply_penalty()
                mujoco.mj_step(m, d)
                qpos[k], qvel[k] = d.qpos, d.qvel
        else:
            from mujoco import rollout

            if self._runner is None:
                self._runner = rollout.Rollout(nthread=0)
            initial = np.empty((1, self._nstate))
            mujoco.mj_getState(m, d, initial[0], self.STATE_SPEC)
            states = np.empty((1, n, self._nstate))
            self._runner.rollout([m], [d], initial, np.ascontiguousarray(controls[None]), control_spec=self.CONTROL_SPEC,
                                 skip_checks=True, nstep=n, initial_warmstart=d.qacc_warmstart.reshape(1, -1).copy(),
                                 state=states, sensordata=np.empty((1, n, 0)), chunk_size=1)
            qpos, qvel = states[0, :, 1:1 + m.nq], states[0, :, 1 + m.nq:1 + m.nq + m.nv]
            mujoco.mj_setState(m, d, states[0, -1], self.STATE_SPEC)
        check_warnings(d, "The hand's rest on its colliders")
        if not np.all(np.isfinite(qpos)):
            raise SimulationError("The hand's rest on its colliders produced non-finite joint angles.")
        return qpos, qvel

    def _controls(self, times, positions, quats, targets, act, bias, collider_rows, steps):
        """The per-step controls (K * steps, nu + 7 nmocap) of K consecutive frames of ``steps``
        steps each, from K + 1 rows of inputs (each frame from its row to the next; each step's
        inputs at its start): the forearm moved linearly (position, normalised quaternion), the
        feed motors carrying the balance and the damping times the pose's rate, the colliders
        likewise interpolated."""
        times = np.asarray(times, dtype=float)
        K, nd, nm = len(times) - 1, self.n_dof, self.nmocap
        dt = np.maximum(np.diff(times), 1e-9)[:, None]
        s = (np.arange(1, steps + 1) / steps)[None, :, None]  # (1, steps, 1)
        out = np.empty((K, steps, 2 * nd + 7 * nm))
        targets = np.asarray(targets, dtype=float)
        feed = self.damping * (targets[1:] - targets[:-1]) / dt  # (K, 23)
        a0, a1 = np.array(act[:-1], dtype=float), np.array(act[1:], dtype=float)
        a0[:, nd:] += bias[:-1] + feed
        a1[:, nd:] += bias[1:] + feed
        out[..., :2 * nd] = a0[:, None] + s * (a1 - a0)[:, None]
        poses = np.empty((K + 1, nm, 7))
        poses[:, 0, :3] = positions
        poses[:, 0, 3:] = quats
        poses[:, 1:] = collider_rows
        flips = np.where(np.einsum("kci,kci->kc", poses[1:, :, 3:], poses[:-1, :, 3:]) < 0, -1.0, 1.0)
        poses[1:, :, 3:] *= np.cumprod(flips, axis=0)[..., None]
        p = poses[:-1, None] + s[..., None] * (poses[1:] - poses[:-1])[:, None]  # (K, steps, nm, 7)
        p[..., 3:] /= np.linalg.norm(p[..., 3:], axis=-1, keepdims=True)
        base = 2 * nd
        out[..., base:base + 3 * nm] = p[..., :3].reshape(K, steps, -1)
        out[..., base + 3 * nm:] = p[..., 3:].reshape(K, steps, -1)
        return out.reshape(K * steps, -1)


def rest_model(hand, colliders, skin=None) -> "mujoco.MjModel":
    """The compiled rest model of a hand with these colliders, compiled once per hand and collider
    shapes (cached on the hand; :class:`..physics.dynamics.HandSim` copies it)."""
    models = hand.__dict__.get("_rest_models")
    if models is None:
        models = {}
        object.__setattr__(hand, "_rest_models", models)
    key = (tuple(c.key() for c in colliders), None if skin is None else skin.key())
    if key not in models:
        if len(models) >= 8:
            models.pop(next(iter(models)))
        models[key] = mjcf.compile_model(hand.mjcf("mocap", muscles=True, colliders=colliders, skin=skin))
    return models[key]


def collider_rows(colliders, frames: Optional[np.ndarray] = None) -> np.ndarray:
    """(N, C, 7) the poses (position, quaternion) of :class:`.ColliderTrack` s at their frames (or
    at the indices ``frames``), each quaternion hemisphere-continuous from the frame before."""
    idx = np.arange(len(colliders[0].positions)) if frames is None else np.asarray(frames)
    rows = np.empty((len(idx), len(colliders), 7))
    for c, track in enumerate(colliders):
        rows[:, c, :3] = track.positions[idx]
        rows[:, c, 3:] = matrix_to_quat(track.rotations[idx])
    flips = np.where(np.einsum("kci,kci->kc", rows[1:, :, 3:], rows[:-1, :, 3:]) < 0, -1.0, 1.0)
    rows[1:, :, 3:] *= np.cumprod(flips, axis=0)[..., None]
    return rows


def rest_track(rest: ContactRest, times, positions, rotations, targets, act, colliders,
               before: Optional[RestFrame] = None, rows: Optional[np.ndarray] = None) -> RestResult:
    """The kinematic poses ``targets`` (N, 23) of a track (its ``times`` (N,), forearm
    ``positions`` (N, 3), ``rotations`` (N, 3, 3), muscles' controls ``act`` (N, 46)) rested on
    its ``colliders`` (:class:`.ColliderTrack` s) with ``rest``.  A frame is rested where a
    collider is within reach of it or of the frame before, and after that while the hand has not
    let go of its deflection (more than LET_GO_RAD from its kinematic pose); each stretch starts
    from the kinematic pose at the frame before it (set down on the colliders at the track's first
    frame, or continued from ``before``, the frame before the track, when given: a window of a
    longer track, as the live preview solves them).  The other frames are the targets themselves.
    ``rows``: the colliders' poses as :func:`collider_rows` gives them, where the caller has them."""
    n = len(times)
    own = in_reach(rest.hand, positions, colliders, own=True)
    near = own.copy()
    near[1:] |= own[:-1]
    if before is not None and before.near:
        near[0] = True
    rows = collider_rows(colliders) if rows is None else rows
    lo, hi = np.asarray(rest.hand.ranges, dtype=float).T
    angles = np.array(targets, dtype=float, copy=True)
    rested = np.zeros(n, dtype=bool)
    frames: list = [None] * n

    def frame(k, q, state):
        return RestFrame(float(times[k]), np.asarray(positions[k], float), np.asarray(rotations[k], float),
                         np.asarray(targets[k], float), np.asarray(act[k], float), rows[k], bool(own[k]), state, q)

    def holding(f: Optional[RestFrame]) -> bool:
        return f is not None and f.state is not None and float(np.max(np.abs(f.q - f.target))) > LET_GO_RAD

    prev = before
    k = 0
    while k < n:
        if not (near[k] or holding(prev)):
            frames[k] = prev = frame(k, angles[k], None)
            k += 1
            continue
        e = k
        if near[k]:
            while e + 1 < n and near[e + 1]:
                e += 1
        else:
            e = min(n - 1, k + 5)  # out of reach but not let go: a few frames at a time
        if prev is None:
            q, states = rest.solve(times[k:e + 1], positions[k:e + 1], rotations[k:e + 1], targets[k:e + 1],
                                   act[k:e + 1], rows[k:e + 1])
        else:
            start = prev.state
            if start is None:
                rest.place(prev.position, prev.rotation, prev.target, prev.rows)
                start = rest.state()
            stack = lambda first, rest_: np.concatenate([np.asarray(first)[None], rest_])  # noqa: E731
            q, states = rest.solve(stack(prev.time, times[k:e + 1]), stack(prev.position, positions[k:e + 1]),
                                   stack(prev.rotation, rotations[k:e + 1]), stack(prev.target, targets[k:e + 1]),
                                   stack(prev.act, act[k:e + 1]), stack(prev.rows, rows[k:e + 1]), start_state=start)
            q, states = q[1:], states[1:]
        for j in range(k, e + 1):
            if j > k and not near[j] and not holding(prev):
                e = j - 1
                break
            # A static rest is inside the joints' ranges: what the heavily damped run overshoots for a
            # frame (an arm slammed down at metres a second) is not shown.
            angles[j], rested[j] = np.clip(q[j - k], lo, hi), True
            frames[j] = prev = frame(j, angles[j].copy(), states[j - k])
        k = e + 1
    return RestResult(angles, rested, tuple(frames))


__all__ = ["CHUNK_FRAMES", "ContactRest", "LET_GO_RAD", "REACH_MARGIN_M", "REST_DAMPING_FACTOR", "REST_MOVE_M", "REST_STEP_S", "RestFrame", "RestResult", "SET_DOWN_S",
           "collider_rows", "hand_reach", "in_reach", "rest_model", "rest_track"]
