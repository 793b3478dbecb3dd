"""Forward dynamics of the tuned hand in MuJoCo: releases, sweeps and forearm-driven runs.

The forearm is a heavy free "drive" body (see mjcf.DRIVE_MASS) pushed by
servos that make it follow the prescribed trajectory (feed-forward
acceleration plus a stiff PD correction).  Unlike a mocap body, it transmits
its accelerations to the hand, so a sudden stop swings the fingers.  The
internal timestep is fixed (mjcf.TIMESTEP) whatever the frame rate of the
input; outputs are interpolated back to the requested times.
"""

import copy
import math

import mujoco
import numpy as np

from ..hand import mjcf
from ..hand.dofs import N_DOF
from ..errors import SimulationError, TrajectoryError
from ..rotations import matrix_to_quat, quat_to_matrix, rotation_log
from .spline import CubicSpline

DRIVE_BANDWIDTH = mjcf.DRIVE_BANDWIDTH

_WARNING_NAMES = {
    int(mujoco.mjtWarning.mjWARN_INERTIA): "bad inertia",
    int(mujoco.mjtWarning.mjWARN_CONTACTFULL): "contact buffer full",
    int(mujoco.mjtWarning.mjWARN_CNSTRFULL): "constraint buffer full",
    int(mujoco.mjtWarning.mjWARN_BADQPOS): "diverged joint positions",
    int(mujoco.mjtWarning.mjWARN_BADQVEL): "diverged joint velocities",
    int(mujoco.mjtWarning.mjWARN_BADQACC): "diverged joint accelerations",
    int(mujoco.mjtWarning.mjWARN_BADCTRL): "bad controls",
}


def check_warnings(data, what="The simulation"):
    """Raise SimulationError if MuJoCo raised any warning (it resets diverged runs silently)."""
    counts = data.warning.number  # one read: the list of warning structs is slow to walk
    if not counts.any():
        return
    for i, name in _WARNING_NAMES.items():
        n = int(counts[i])
        if n:
            raise SimulationError(
                f"{what} became unstable: MuJoCo reported {name} {n} time(s); "
                "lower the stiffness scale or slow the motion."
            )


class HandSim:
    """A MuJoCo hand (fixed or driven forearm) with the DOFs addressed in DOF_NAMES order."""

    def __init__(self, hand, forearm="fixed", model=None):
        """``model``: a compiled model of this hand and ``forearm`` kind to start from (default:
        the hand's own, :meth:`TunedHand.compiled`); it is copied, never changed (a copy costs a
        fraction of a compile: a bake or a live cache of a hand already simulated compiles
        nothing)."""
        self.hand = hand
        self.model = copy.copy(model if model is not None else hand.compiled(forearm))
        self.data = mujoco.MjData(self.model)
        self.qadr = mjcf.dof_qpos_addresses(self.model)
        self.vadr = mjcf.dof_qvel_addresses(self.model)
        self.free = forearm == "free"
        ranges = np.asarray(hand.ranges)
        self._lo, self._hi = ranges[:, 0], ranges[:, 1]
        self._k_lim = hand.limit_stiffness if hand.limit_mode == "penalty" else None

    def set_damping(self, damping):
        """Joint damping (23,) in DOF_NAMES order, N m s/rad."""
        self.model.dof_damping[self.vadr] = damping

    def set_gravity(self, gravity):
        self.model.opt.gravity[:] = gravity

    def set_state(self, q, qdot=None):
        self.data.qpos[self.qadr] = q
        self.data.qvel[self.vadr] = 0.0 if qdot is None else qdot
        mujoco.mj_forward(self.model, self.data)

    def q(self):
        return self.data.qpos[self.qadr].copy()

    def apply_penalty(self):
        """The paper's limit springs (eq. 2-3) as applied joint torques."""
        if self._k_lim is None:
            return
        q = self.data.qpos[self.qadr]
        tau = self._k_lim * (np.minimum(q - self._lo, 0.0) * -1.0 - np.maximum(q - self._hi, 0.0))
        self.data.qfrc_applied[self.vadr] = tau

    def step(self, n):
        """Advance n internal steps (the penalty limits need one step at a time)."""
        if self._k_lim is None:
            mujoco.mj_step(self.model, self.data, nstep=n)
            return
        for _ in range(n):
            self.apply_penalty()
            mujoco.mj_step(self.model, self.data)

    def run_released(self, duration, record_every=2, stop=None):
        """Step a fixed-forearm hand for up to ``duration`` s from its current state.

        Returns (times, q (T,23)).  ``stop(times, q)`` may end the run early; it
        is asked every 50 ms of simulated time.
        """
        n = int(round(duration / (mjcf.TIMESTEP * record_every)))
        out = np.empty((n + 1, N_DOF))
        out[0] = self.q()
        check_every = max(1, int(round(0.05 / (mjcf.TIMESTEP * record_every))))
        k = 0
        for k in range(1, n + 1):
            self.step(record_every)
            out[k] = self.data.qpos[self.qadr]
            if k % check_every == 0:
                if not np.all(np.isfinite(out[k])):
                    break
                if stop is not None and stop(k, out[: k + 1]):
                    break
        check_warnings(self.data)
        if not np.all(np.isfinite(out[: k + 1])):
            raise SimulationError("The simulation produced non-finite joint angles.")
        return np.arange(k + 1) * mjcf.TIMESTEP * record_every, out[: k + 1]


def validate_trajectory(times, positions, quaternions):
    """(times, positions, unit quaternions hemisphere-continuous) checked; TrajectoryError with one
    sentence otherwise."""
    try:
        t = np.asarray(times, dtype=float)
        p = np.asarray(positions, dtype=float)
        qt = np.asarray(quaternions, dtype=float)
    except (TypeError, ValueError):
        raise TrajectoryError("The forearm trajectory must be numeric arrays.") from None
    if t.ndim != 1 or len(t) < 2:
        raise TrajectoryError("The forearm trajectory needs at least two times.")
    if p.shape != (len(t), 3) or qt.shape != (len(t), 4):
        raise TrajectoryError(
            f"The forearm trajectory needs positions of shape ({len(t)}, 3) and quaternions of shape ({len(t)}, 4)."
        )
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p)) and np.all(np.isfinite(qt))):
        raise TrajectoryError("The forearm trajectory contains NaN or infinite values.")
    if np.any(np.diff(t) <= 0):
        raise TrajectoryError("The forearm trajectory's times must be strictly increasing.")
    norms = np.linalg.norm(qt, axis=1)
    if np.any(norms < 1e-6):
        raise TrajectoryError("The forearm trajectory contains a zero quaternion.")
    qt = qt / norms[:, None]
    # Same hemisphere as the previous key, so the spline takes the short way.
    for i in range(1, len(qt)):
        if np.dot(qt[i], qt[i - 1]) < 0:
            qt[i] = -qt[i]
    return t, p, qt


def drive_targets(times, positions, quaternions, step_times):
    """Dense forearm targets at ``step_times``: position, velocity, acceleration,
    rotation matrices, angular velocity and acceleration (world frame)."""
    t, p, qt = validate_trajectory(times, positions, quaternions)
    ts = np.clip(step_times, t[0], t[-1])
    ps = CubicSpline(t, p)
    qs = CubicSpline(t, qt)
    pos, vel, acc = ps(ts), ps(ts, 1), ps(ts, 2)
    R = quat_to_matrix(qs(ts))
    dt = mjcf.TIMESTEP
    # Angular velocity from consecutive dense rotations (the spline is C2, so
    # these differences are smooth); acceleration by central differences.
    if len(ts) > 1:
        rel = R[1:] @ np.swapaxes(R[:-1], 1, 2)
        w_mid = rotation_log(rel) / np.diff(ts)[:, None].clip(min=1e-12)
        omega = np.empty((len(ts), 3))
        omega[1:-1] = 0.5 * (w_mid[1:] + w_mid[:-1])
        omega[0], omega[-1] = w_mid[0], w_mid[-1]
        alpha = np.gradient(omega, dt, axis=0)
    else:
        omega = np.zeros((1, 3))
        alpha = np.zeros((1, 3))
    return pos, vel, acc, R, omega, alpha


# MuJoCo's joint limits are soft over a couple of timesteps, so a finger flung at
# its limit (a dead stop of a 20 rad/s swing) can pass it by the distance it
# travels in those steps.  A run that ends with any joint more than this past its
# range is redone with the timestep halved (and the limits' time constant with
# it), up to MAX_SUBSTEPS: ordinary motion costs one run, only violent shots more.
LIMIT_OVERSHOOT_RAD = math.radians(0.4)
MAX_SUBSTEPS = 8


def row_overshoots(q, lo, hi):
    """How far (radians) the joint deepest past its range ``lo``..``hi`` is in each row of ``q``
    (negative where every joint is inside its range)."""
    return np.max(np.maximum(lo - q, q - hi), axis=-1)


def limit_overshoot(q, lo, hi):
    """:func:`row_overshoots` over all the rows of ``q`` at once."""
    return float(np.max(row_overshoots(q, lo, hi)))


def run_driven(hand, times, positions, quaternions, preroll=0.0, initial_q=None, record_frames=False):
    """Simulate the hand with the forearm on a prescribed trajectory.

    Returns (q at ``times`` (T,23), forearm rotations at ``times`` (T,3,3)).
    The run starts at ``times[0] - preroll`` (holding the first pose during the
    pre-roll) from the static equilibrium of the first pose, or ``initial_q``.
    The internal timestep is mjcf.TIMESTEP, whatever the sampling of the
    trajectory, divided by 2, 4 or 8 where the motion is violent enough to push
    a joint past its range (see LIMIT_OVERSHOOT_RAD).
    """
    lo, hi = np.asarray(hand.ranges, dtype=float).T
    substeps = 1
    while True:
        result = _run_driven(hand, times, positions, quaternions, preroll, initial_q, record_frames, substeps)
        q = result[1] if record_frames else result[0]
        overshoot = limit_overshoot(q, lo, hi)
        if overshoot <= LIMIT_OVERSHOOT_RAD or substeps >= MAX_SUBSTEPS:
            return result
        substeps *= 2


class ForearmDrive:
    """The hand on its free, driven forearm: one MuJoCo model, placed at a state and run along
    dense forearm targets.  The bake runs it over a whole trajectory; the live preview
    (:mod:`.stepping`) one frame at a time from a saved state, so both are the same physics.

    The drive is six servos in the model (see ``mjcf._drive_actuators``) pulling the forearm to
    a mocap target, so a run is one call of MuJoCo's rollout over precomputed per-step controls
    (the targets and their feed-forward): no Python per step, where a drive computed in Python
    (forces written before every step) cost about as much as the step itself."""

    # What a run sets before each step: the servos' feed-forward, the target's pose.
    CONTROL_SPEC = int(mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS
                       | mujoco.mjtState.mjSTATE_MOCAP_QUAT)
    STATE_SPEC = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)

    def __init__(self, hand, substeps=1, model=None, shared=None, muscles=False, colliders=(), skin=None):
        """``shared``: a drive of the same hand whose MuJoCo model, data and rollout runner this
        one uses at its own step (every run sets the step and the limits' time constant), so a
        finer drive costs no model copy and continues from whatever state the data holds.
        ``muscles``: the model with the hand's active muscles (:mod:`.muscles`); ``colliders``:
        with these :class:`..contact.Collider` s as mocap bodies (a model of its own, compiled
        here), and ``skin`` the hand's collision shapes (:class:`..contact.shapes.ContactShapes`,
        None: the model's).  Their controls follow the drive's in every control row (see
        :meth:`with_inputs`)."""
        self.substeps = substeps
        self.muscles = shared.muscles if shared is not None else bool(muscles)
        self.colliders = shared.colliders if shared is not None else tuple(colliders)
        self.nmocap = 1 + len(self.colliders)
        self.dt = mjcf.TIMESTEP / substeps
        if shared is not None:
            self.sim, self._base_solref, self._nstate = shared.sim, shared._base_solref, shared._nstate
            self._runner = shared._runner
        else:
            if model is None:
                model = (hand.compiled("free", muscles=self.muscles) if not self.colliders else
                         mjcf.compile_model(hand.mjcf("free", muscles=self.muscles, colliders=self.colliders,
                                                      skin=skin)))
            self.sim = HandSim(hand, forearm="free", model=model)
            self._base_solref = self.sim.model.jnt_solref[:, 0].copy()
            self._nstate = mujoco.mj_stateSize(self.sim.model, self.STATE_SPEC)
            self._runner = [None]  # MuJoCo's rollout runner, made on the first run (no threads)
        m = self.sim.model
        # The limits as stiff as the step allows (time constant 2 dt, see mjcf.LIMIT_SOLREF); the
        # base step runs on the compiled values themselves.
        self._solref = self._base_solref if substeps == 1 else np.minimum(self._base_solref, 2 * self.dt)
        self._set_step(self.dt)
        self.body = m.body("forearm").id
        self.mass, self.inertia = mjcf.DRIVE_MASS, mjcf.DRIVE_INERTIA
        self.kv = 2.0 * DRIVE_BANDWIDTH
        self.nu = 6 + (2 * N_DOF if self.muscles else 0)
        if (m.nu != self.nu or mujoco.mj_stateSize(m, self.CONTROL_SPEC) != self.nu + 7 * self.nmocap
                or m.actuator(0).name != mjcf.DRIVE_ACTUATORS[0]):
            raise SimulationError("The driven hand model lacks its drive (six servos, a target) or has other actuators.")

    def _set_step(self, timestep):
        m = self.sim.model
        m.opt.timestep = timestep
        m.jnt_solref[:, 0] = self._solref

    def place(self, pos, R, vel, omega, q, colliders=None):
        """Set the forearm's pose and velocity (world), the hand's DOFs (at rest) and the
        colliders' poses ((C, 7): position, quaternion)."""
        m, d = self.sim.model, self.sim.data
        mujoco.mj_resetData(m, d)  # a fresh start: no warnings, forces or warm start of an earlier run
        if colliders is not None and len(colliders):
            d.mocap_pos[1:] = np.asarray(colliders)[:, :3]
            d.mocap_quat[1:] = np.asarray(colliders)[:, 3:]
        d.qpos[0:3] = pos
        d.qpos[3:7] = matrix_to_quat(R)
        d.qvel[:] = 0.0
        d.qvel[0:3] = vel
        d.qvel[3:6] = np.asarray(R).T @ omega  # free-joint angular velocity is in the body frame
        d.qpos[self.sim.qadr] = q
        mujoco.mj_forward(m, d)

    def state(self):
        """The full state (qpos, qvel) as copies."""
        return self.sim.data.qpos.copy(), self.sim.data.qvel.copy()

    def restore(self, qpos, qvel, warmstart=None):
        """Back to a saved state (warnings cleared with the rest; the solver's warm start the
        saved one, else zero)."""
        m, d = self.sim.model, self.sim.data
        mujoco.mj_resetData(m, d)
        d.qpos[:] = qpos
        d.qvel[:] = qvel
        mujoco.mj_forward(m, d)
        if warmstart is not None:
            d.qacc_warmstart[:] = warmstart

    def controls(self, pos, vel, acc, R, omega, alpha, quats=None):
        """Per-step controls (n, 13) for targets at the start of each of n steps (n+1 targets,
        the last the run's end): the servos' feed-forward in the target frame (mass x
        acceleration + kv x velocity; likewise in rotation), then the target's position and
        orientation.  ``R`` may be None when ``quats`` (unit, w >= 0) are given."""
        n = len(pos) - 1
        if quats is None:
            quats = matrix_to_quat(np.asarray(R)[:n])
        return self._control_rows(pos[:n], vel[:n], acc[:n], quats[:n], omega[:n], alpha[:n],
                                  None if R is None else np.asarray(R)[:n])

    def controls_many(self, pos, vel, acc, quats, omega, alpha):
        """:meth:`controls` of K runs at once: targets (K, n+1, .) -> controls (K, n, 13)."""
        K, n = pos.shape[0], pos.shape[1] - 1

        def rows(a):
            return a[:, :n].reshape(K * n, a.shape[-1])

        return self._control_rows(rows(pos), rows(vel), rows(acc), rows(quats), rows(omega),
                                  rows(alpha)).reshape(K, n, 13)

    def with_inputs(self, controls, act_start=None, act_end=None, colliders_start=None, colliders_end=None):
        """Drive controls (n, 13) with the muscles' and the colliders' between them: per step the
        muscles' activation (46,: the DOFs' tensions, then their motors') interpolated linearly
        from ``act_start`` at the first step's start toward ``act_end`` at the run's end, and each
        collider's pose ((C, 7): position, unit quaternion) likewise (the quaternion normalised);
        (n, nu + 7 nmocap).  Without muscles or colliders the controls as they are."""
        return self.with_inputs_many(controls[None], *(None if a is None else np.asarray(a)[None] for a in
                                                       (act_start, act_end, colliders_start, colliders_end)))[0]

    def with_inputs_many(self, controls, act_start=None, act_end=None, colliders_start=None, colliders_end=None):
        """:meth:`with_inputs` of K runs of n steps at once: controls (K, n, 13), activations at
        their starts and ends (K, 46), collider poses (K, C, 7) -> (K, n, nu + 7 nmocap)."""
        if not self.muscles and not self.colliders:
            return controls
        K, n = controls.shape[:2]
        nu, C = self.nu, len(self.colliders)
        s = (np.arange(n) / n)[None, :, None]
        out = np.empty((K, n, nu + 7 * self.nmocap))
        out[..., 0:6] = controls[..., 0:6]
        if self.muscles:
            out[..., 6:nu] = act_start[:, None] + s * (act_end - act_start)[:, None]
        pos, quat = nu, nu + 3 * self.nmocap
        out[..., pos:pos + 3] = controls[..., 6:9]
        out[..., quat:quat + 4] = controls[..., 9:13]
        if C:
            a, b = colliders_start[:, None], colliders_end[:, None]  # (K, 1, C, 7)
            sc = s[..., None]
            p = a[..., :3] + sc * (b[..., :3] - a[..., :3])
            q = a[..., 3:] + sc * (b[..., 3:] - a[..., 3:])
            q /= np.linalg.norm(q, axis=-1, keepdims=True)
            out[..., pos + 3:quat] = p.reshape(K, n, 3 * C)
            out[..., quat + 4:] = q.reshape(K, n, 4 * C)
        return out

    def _control_rows(self, pos, vel, acc, quats, omega, alpha, R=None):
        if R is None:
            R = quat_to_matrix(quats)
        n = len(pos)
        out = np.empty((n, 13))
        world = np.empty((n, 2, 3))
        world[:, 0] = self.mass * (acc + self.kv * vel)
        world[:, 1] = self.inertia * (alpha + self.kv * omega)
        # Into the target frame: R^T v, both vectors of each step at once.
        out[:, 0:6] = np.matmul(world, R).reshape(n, 6)
        out[:, 6:9] = pos
        out[:, 9:13] = quats
        return out

    def run(self, pos, vel, acc, R, omega, alpha, timestep=None, quats=None):
        """Step once per target after the first (targets at the start of each step); returns
        the qpos after each step, the first row the state before (n+1, nq).  ``timestep``
        overrides the step; ``quats`` are the targets ``R`` as unit quaternions (w >= 0) when
        the caller has them.  The data holds the last step's state afterwards."""
        return self.run_controls(self.controls(pos, vel, acc, R, omega, alpha, quats), timestep)

    def run_controls(self, controls, timestep=None):
        """:meth:`run` from the per-step controls (n, 13) of :meth:`controls`."""
        before = self.sim.data.qpos.copy()
        qpos, _ = self.run_states(controls, timestep)
        return np.concatenate([before[None], qpos])

    def run_states(self, controls, timestep=None):
        """(qpos (n, nq), qvel (n, nv)) after each of the n steps of ``controls`` (n, 13) from
        the data's state; the data holds the last afterwards."""
        sim = self.sim
        m, d = sim.model, sim.data
        self._set_step(self.dt if timestep is None else timestep)
        n = len(controls)
        if sim._k_lim is None:
            return self._rollout_states(controls)
        # The paper's penalty limits are torques read from the state: one step at a time.
        qpos, qvel = np.empty((n, m.nq)), np.empty((n, m.nv))
        nu, nm = self.nu, self.nmocap
        for k in range(n):
            d.ctrl[0:nu] = controls[k, 0:nu]
            d.mocap_pos[:] = controls[k, nu:nu + 3 * nm].reshape(nm, 3)
            d.mocap_quat[:] = controls[k, nu + 3 * nm:nu + 7 * nm].reshape(nm, 4)
            sim.apply_penalty()
            mujoco.mj_step(m, d)
            qpos[k], qvel[k] = d.qpos, d.qvel
            if k % 500 == 0 and not np.all(np.isfinite(d.qpos)):
                qpos[k + 1:], qvel[k + 1:] = d.qpos, d.qvel
                break
        return qpos, qvel

    def _rollout_states(self, controls):
        from mujoco import rollout

        m, d = self.sim.model, self.sim.data
        n = len(controls)
        if self._runner[0] is None:
            self._runner[0] = rollout.Rollout(nthread=0)
        initial = np.empty((1, self._nstate))
        mujoco.mj_getState(m, d, initial[0], self.STATE_SPEC)
        warm = d.qacc_warmstart.reshape(1, -1).copy()
        states = np.empty((1, n, self._nstate))
        self._runner[0].rollout([m], [d], initial, np.ascontiguousarray(controls[None]), control_spec=self.CONTROL_SPEC,
                              skip_checks=True, nstep=n, initial_warmstart=warm, state=states,
                              sensordata=np.empty((1, n, 0)), chunk_size=1)
        # FULLPHYSICS lays the state out as time, qpos, qvel, ...
        return states[0, :, 1:1 + m.nq], states[0, :, 1 + m.nq:1 + m.nq + m.nv]


def _run_driven(hand, times, positions, quaternions, preroll, initial_q, record_frames, substeps):
    from .statics import equilibrium
    from ..forearm import orientation, gravity_vector

    t, p, qt = validate_trajectory(times, positions, quaternions)
    dt = mjcf.TIMESTEP / substeps
    t0 = t[0] - max(float(preroll), 0.0)
    n = int(math.ceil((t[-1] - t0) / dt - 1e-9))
    step_times = t0 + dt * np.arange(n + 1)
    pos, vel, acc, R, omega, alpha = drive_targets(t, p, qt, step_times)

    drive = ForearmDrive(hand, substeps)
    sim, m, d = drive.sim, drive.sim.model, drive.sim.data
    if initial_q is None:
        inc, rot = orientation(R[0])
        G = gravity_vector(inc, rot) * abs(m.opt.gravity[2])
        args, kwargs = hand.statics_args()
        initial_q = equilibrium(hand.tree, G, *args, **kwargs)[0][0]
    drive.place(pos[0], R[0], vel[0], omega[0], initial_q)
    qpos_hist = drive.run(pos, vel, acc, R, omega, alpha)
    n = len(qpos_hist) - 1
    q_hist = qpos_hist[:, sim.qadr]
    R_hist = quat_to_matrix(qpos_hist[:, 3:7])
    check_warnings(d)
    if not np.all(np.isfinite(q_hist)):
        raise SimulationError("The simulation produced non-finite joint angles.")
    if record_frames:
        return step_times, q_hist, R_hist
    out = np.empty((len(t), N_DOF))
    for j in range(N_DOF):
        out[:, j] = np.interp(t, step_times, q_hist[:, j])
    idx = np.clip(np.searchsorted(step_times, t - 1e-12), 0, n)
    return out, R_hist[idx]
