"""The forearm-driven simulation advanced one animation frame at a time: the live preview and
the Blender bakes, one code path, so a preview played from the first frame is the bake.

A frame's state is advanced to the next with the forearm's motion between the two frames
interpolated, on the driven model of :class:`.dynamics.ForearmDrive`, at the fixed internal
step.  The interpolation is a cubic Hermite segment per frame, in position and in the
quaternion's components (normalised): it starts with the velocity the previous segment ended
with, so the drive's targets are continuous in position and velocity from frame to frame (no
kick at frame boundaries), and it ends with the velocity of the parabola through the last three
frames (a second-order estimate that needs no future frame).

What no interpolation knows is the motion inside a frame.  Measured on the sample scene's
flick (the forearm at 660 degrees/s), interpolating every frame puts the forearm up to 1.1
degrees off its true path and a finger DOF 4.7 degrees off a run that reads the scene at 120 Hz
(as the bakes used to).  So where the arm's motion changes fast (:func:`needs_subframes`: the
turn or the wrist's travel from one frame to the next changes by more than SUBFRAME_TURN_DEG or
SUBFRAME_MOVE_M), the caller reads the scene at sub-frames (120 Hz) inside that frame and the
state is advanced through them: 16 frames of the sample's 250, and the hand within 0.75 degree
of the 120 Hz run everywhere.  Where the motion is smooth the interpolation's error is far
below that.
"""

import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from ..errors import SimulationError, TrajectoryError
from ..hand import mjcf
from ..rotations import matrix_to_quat, quat_of, quat_to_matrix, turn_between
from .dynamics import LIMIT_OVERSHOOT_RAD, MAX_SUBSTEPS, ForearmDrive, check_warnings

# Where the forearm's motion changes faster than this from one frame to the next, its path
# inside the frame is read at sub-frames (see the module's doc for the measurement).
SUBFRAME_TURN_DEG = 2.0
SUBFRAME_MOVE_M = 0.01
SUBFRAME_RATE_HZ = 120.0


def subframes_per_frame(fps):
    """How many readings a frame gets where its motion changes fast (5 at 24 fps)."""
    return max(1, int(round(SUBFRAME_RATE_HZ / fps)))


def needs_subframes(before, previous, current):
    """Whether the motion from ``previous`` to ``current`` (each (position, rotation)) turns or
    travels otherwise than from ``before`` to ``previous`` by more than the thresholds (the
    second difference: the arm accelerating or stopping hard within the frame)."""
    if before is None or previous is None:
        return False
    (p0, R0), (p1, R1), (p2, R2) = before, previous, current
    w1, w0 = turn_between(R1, R2), turn_between(R0, R1)
    if math.degrees(float(np.linalg.norm(w1 - w0))) > SUBFRAME_TURN_DEG:
        return True
    return float(np.linalg.norm(np.asarray(p2) - 2 * np.asarray(p1) + np.asarray(p0))) > SUBFRAME_MOVE_M


@dataclass(frozen=True)
class LiveState:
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


def _hermite(n, h, y0, y1, d0, d1):
    """Value, first and second derivative (each (n+1, dim)) of the cubic Hermite segment of
    duration h at its n+1 evenly spaced step times."""
    value, slope, curve = _hermite_basis(n)
    Y = np.vstack([y0, h * d0, y1, h * d1])
    return value @ Y, (slope @ Y) / h, (curve @ Y) / (h * h)


def _end_slope(previous, t0, y0, t1, y1):
    """d y/dt at t1 of the parabola through (previous), (t0, y0), (t1, y1); the chord's slope
    without a frame before."""
    if previous is None:
        return (y1 - y0) / (t1 - t0)
    tp, yp = previous
    a, b = t0 - tp, t1 - t0
    # Three-point backward difference on an uneven grid.
    return (b / (a * (a + b))) * yp - ((a + b) / (a * b)) * y0 + ((2 * b + a) / (b * (a + b))) * y1


def _omega(quat, rate):
    """World angular velocity of the normalised quaternion path (rows of quat, d quat/dt)."""
    norm = np.linalg.norm(quat, axis=1, keepdims=True)
    n = quat / norm
    nd = (rate - n * np.sum(n * rate, axis=1, keepdims=True)) / norm
    w, v = n[:, :1], -n[:, 1:]  # conj(n)
    dw, dv = nd[:, :1], nd[:, 1:]
    # vector part of nd * conj(n)
    vec = dw * v + w * dv + np.cross(dv, v)
    return 2.0 * vec


class LiveSim:
    """Advances a tuned hand's driven simulation frame by frame; holds MuJoCo models only."""

    def __init__(self, hand):
        self.hand = hand
        self._drives = {}
        self.ranges = np.asarray(hand.ranges, dtype=float)
        self._last = None  # (drive, state) the drive's MuJoCo data holds now: no restore needed

    def _drive(self, substeps):
        if substeps not in self._drives:
            self._drives[substeps] = ForearmDrive(self.hand, substeps)
        return self._drives[substeps]

    def start(self, time, position, rotation, q=None):
        """The state at rest in the static equilibrium of this forearm pose (or at ``q``): where a
        bake starting at this frame starts."""
        from ..forearm import gravity_vector, orientation
        from .statics import equilibrium

        position, rotation = _checked(position, rotation)
        drive = self._drive(1)
        if q is None:
            inc, rot = orientation(rotation)
            G = gravity_vector(inc, rot) * abs(drive.sim.model.opt.gravity[2])
            args, kwargs = self.hand.statics_args()
            q = equilibrium(self.hand.tree, G, *args, **kwargs)[0][0]
        drive.place(position, rotation, np.zeros(3), np.zeros(3), q)
        qpos, qvel = drive.state()
        state = LiveState(float(time), np.array(q, dtype=float), qpos, qvel, position, matrix_to_quat(rotation),
                          np.zeros(3), np.zeros(4), None, True)
        self._last = (drive, state)
        return state

    def advance(self, state, time, position, rotation):
        """The state at ``time`` (after ``state.time``), the forearm at this pose then."""
        position, rotation = _checked(position, rotation)
        t0, t1 = state.time, float(time)
        if not t1 > t0:
            raise TrajectoryError(f"A live step must go forward in time ({t0:.4f} s -> {t1:.4f} s).")
        q1 = quat_of(rotation)
        if np.dot(q1, state.quat) < 0:
            q1 = -q1
        prev_p = prev_q = None
        if state.previous is not None:
            tp, pp, qp = state.previous
            prev_p, prev_q = (tp, pp), (tp, qp)
        v1 = _end_slope(prev_p, t0, state.position, t1, position)
        r1 = _end_slope(prev_q, t0, state.quat, t1, q1)

        substeps = 1
        while True:
            qpos, qvel, q_hist = self._run(state, t1, position, q1, v1, r1, substeps)
            lo, hi = self.ranges.T
            overshoot = float(np.max(np.maximum(lo - q_hist, q_hist - hi)))
            if overshoot <= LIMIT_OVERSHOOT_RAD or substeps >= MAX_SUBSTEPS:
                break
            substeps *= 2
        new = LiveState(t1, q_hist[-1].copy(), qpos, qvel, position, q1, v1, r1,
                        (t0, state.position, state.quat), False)
        self._last = (self._drive(substeps), new)
        return new

    def advance_frame(self, state, time, position, rotation, between=()):
        """:meth:`advance` to a frame through the sub-frame readings ``between`` ((time,
        position, rotation), in order) when the motion inside it was read."""
        for t, p, R in between:
            state = self.advance(state, t, p, R)
        return self.advance(state, time, position, rotation)

    def _run(self, state, t1, p1, q1, v1, r1, substeps):
        drive = self._drive(substeps)
        t0 = state.time
        h = t1 - t0
        n = max(1, int(math.ceil(h / drive.dt - 1e-9)))
        # Position and quaternion in one Hermite evaluation (columns 0-2 and 3-6).
        y, dy, ddy = _hermite(n, h, np.concatenate([state.position, state.quat]), np.concatenate([p1, q1]),
                              np.concatenate([state.velocity, state.quat_rate]), np.concatenate([v1, r1]))
        pos, vel, acc = y[:, :3], dy[:, :3], ddy[:, :3]
        quat, rate = y[:, 3:], dy[:, 3:]
        unit = quat / np.linalg.norm(quat, axis=1, keepdims=True)
        unit *= np.where(unit[:, :1] < 0, -1.0, 1.0)  # w >= 0, as matrix_to_quat gives
        omega = _omega(quat, rate)
        alpha = np.empty_like(omega)  # d omega / dt: central differences, one-sided at the ends
        step = h / n
        if n > 1:
            alpha[1:-1] = (omega[2:] - omega[:-2]) / (2.0 * step)
        alpha[0] = (omega[1] - omega[0]) / step
        alpha[-1] = (omega[-1] - omega[-2]) / step
        if self._last is None or self._last[0] is not drive or self._last[1] is not state:
            drive.restore(state.qpos, state.qvel)
        self._last = None
        qpos_hist = drive.run(pos, vel, acc, None, omega, alpha, timestep=step, quats=unit)
        check_warnings(drive.sim.data)
        q_hist = qpos_hist[:, drive.sim.qadr]
        if not np.all(np.isfinite(q_hist)):
            raise SimulationError("The live simulation produced non-finite joint angles.")
        qpos, qvel = drive.state()
        return qpos, qvel, q_hist


def _checked(position, rotation):
    p = np.asarray(position, dtype=float).reshape(3)
    R = np.asarray(rotation, dtype=float).reshape(3, 3)
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(R))):
        raise TrajectoryError("The forearm's pose is NaN or infinite.")
    return p, R


def simulate_frames(hand, times, positions, rotations, between=None, preroll=0.0, restarts=()):
    """DOF angles (T, 23) at whole frames, as the live preview simulates them: from the static
    equilibrium of the first frame (after ``preroll`` seconds holding it), frame to frame,
    through the sub-frame readings ``between`` (frame index -> [(time, position, rotation)]
    inside the step that ends at it), restarting from the equilibrium at each index of
    ``restarts`` (cuts in the animation)."""
    between = between or {}
    sim = LiveSim(hand)
    out = np.empty((len(times), len(hand.ranges)))
    state = None
    for k in range(len(times)):
        if state is None or k in restarts:
            if k == 0 and preroll > 0:
                state = sim.start(times[0] - preroll, positions[0], rotations[0])
                state = sim.advance(state, times[0], positions[0], rotations[0])
            else:
                state = sim.start(times[k], positions[k], rotations[k])
        else:
            state = sim.advance_frame(state, times[k], positions[k], rotations[k], between.get(k, ()))
        out[k] = state.q
    return out


__all__ = ["LiveSim", "LiveState", "needs_subframes", "simulate_frames", "subframes_per_frame"]
