"""Sampling the relaxed hand over all forearm orientations (paper 4.1) into a grid.

Rows are inclinations from -90 to +90 degrees, columns rotations from -180
(inclusive) to +180 (exclusive), both at ``rotation_step_deg``.  Two samplers
fill the same grid:

* ``static``: the exact static equilibrium at each grid point (statics.py;
  along the paper's sweep path where the hand is bistable), row by row up
  from the hanging pole, each row warm-started from the one below.  Cells across which
  the pose snaps between branches are resampled 8 x 8 times finer.
* ``sweep``: the paper's procedure: for each rotation column an 8 s simulated
  sweep of the forearm from hanging down (slightly behind the body) to
  pointing up (leaning back), the axial rotation adjusted every step to hold
  the column's rotation; the actual inclination, rotation and the 23 DOFs are
  stored when the arm passes each row.
"""

import math
import time

import numpy as np

from .dofs import N_DOF
from .paper_data import GRAVITY_M_S2
from .errors import RelaxedHandError
from .forearm import forearm_rotation, gravity_vectors, orientation
from .statics import CONTINUATION_STEP, Continuation, equilibrium

SWEEP_SECONDS = 8.0


def grid_axes(step_deg):
    """(inclinations, rotations) in radians of a grid with this spacing."""
    step = float(step_deg)
    if not (math.isfinite(step) and 0.25 <= step <= 30 and abs(180.0 / step - round(180.0 / step)) < 1e-9):
        raise RelaxedHandError(f"The grid spacing must divide 180 degrees and lie in 0.25..30, not {step_deg!r}.")
    n_inc = int(round(180.0 / step)) + 1
    n_rot = int(round(360.0 / step))
    inc = np.radians(np.linspace(-90.0, 90.0, n_inc))
    rot = np.radians(-180.0 + step * np.arange(n_rot))
    return inc, rot


# A cell whose corner poses differ by more than this in any DOF holds a snap
# between the two branches of a bistable region (smooth cells change by a few
# degrees at most); such cells are resampled REFINE x REFINE times finer,
# continued upward like the coarse columns so they follow the same branches.
JUMP_RAD = math.radians(8.0)
REFINE = 8


def _march_rows(hand, incs, rots, progress=None, share=1.0):
    """Steady states on a (len(incs), len(rots)) grid by continuation up each column.

    The march passes through the same levels as statics.relaxed_poses (every
    multiple of CONTINUATION_STEP) as well as the grid's own rows, so each
    column follows the branch that steady_state follows.
    """
    params = (hand.set_points, hand.stiffness, hand.ranges, hand.limit_mode, hand.limit_stiffness)
    n_levels = int(round(math.pi / CONTINUATION_STEP))
    levels = set(np.round(-0.5 * math.pi + CONTINUATION_STEP * np.arange(n_levels + 1), 12))
    levels |= set(np.round(incs, 12))
    Q = np.empty((len(incs), len(rots), N_DOF))
    q = np.broadcast_to(np.asarray(hand.set_points, dtype=float), (len(rots), N_DOF)).copy()
    rows = {round(float(x), 12): i for i, x in enumerate(incs)}
    path = Continuation(len(rots))
    everyone = np.ones(len(rots), dtype=bool)
    for n, level in enumerate(sorted(levels)):
        if level > incs[-1] + 1e-12:
            break
        G = gravity_vectors(np.full(len(rots), level), rots) * GRAVITY_M_S2
        q, ok, _ = equilibrium(hand.tree, G, *params, q0=path.predict(q, everyone, np.full(len(rots), level)))
        path.advance(q, everyone, np.full(len(rots), level))
        if not ok.all():
            raise RelaxedHandError(f"The static equilibrium did not converge at inclination {math.degrees(level):.0f} deg.")
        if level in rows:
            Q[rows[level]] = q
        if progress is not None:
            progress(share * (n + 1) / len(levels))
    return Q


def jump_cells(Q):
    """(M, 2) (row, column) of the cells whose corners differ by more than JUMP_RAD."""
    Qx = np.concatenate([Q, Q[:, :1]], axis=1)
    corners = np.stack([Qx[:-1, :-1], Qx[:-1, 1:], Qx[1:, :-1], Qx[1:, 1:]])
    spread = np.max(np.max(corners, axis=0) - np.min(corners, axis=0), axis=-1)
    return np.argwhere(spread > JUMP_RAD)


def _refine(hand, Q, inc, rot, cells, progress=None):
    """Sub-grids of the cells in ``cells``: (M, S+1, S+1, 23), nominal coordinates.

    Refined cells stack into vertical runs (one grid column, consecutive rows).
    Each run's fine rotations start from the coarse corner poses at its bottom
    row and march upward in steps of a sub-cell, as the coarse columns do, so
    the sub-grid follows the same branches as steady_state.  All runs march
    together, one batched solve per step.
    """
    params = (hand.set_points, hand.stiffness, hand.ranges, hand.limit_mode, hand.limit_stiffness)
    step = inc[1] - inc[0]
    frac = np.linspace(0.0, 1.0, REFINE + 1)
    n_r = len(rot)
    sub = np.empty((len(cells), REFINE + 1, REFINE + 1, N_DOF))
    index = {(int(a), int(b)): m for m, (a, b) in enumerate(cells)}
    runs = []  # (column, first row, last row)
    for (row, col) in sorted(index, key=lambda rc: (rc[1], rc[0])):
        if runs and runs[-1][0] == col and runs[-1][2] == row - 1:
            runs[-1][2] = row
        else:
            runs.append([col, row, row])
    if not runs:
        return sub
    q = np.concatenate(
        [np.where((frac <= 0.5)[:, None], Q[k0, col], Q[k0, (col + 1) % n_r]) for col, k0, _ in runs]
    )
    r_all = np.concatenate([rot[col] + step * frac for col, _, _ in runs])
    base = np.repeat([inc[k0] for _, k0, _ in runs], REFINE + 1)
    steps_of = np.repeat([(k1 - k0 + 1) * REFINE for _, k0, k1 in runs], REFINE + 1)
    width = REFINE + 1
    path = Continuation(len(q))
    for t in range(int(steps_of.max()) + 1):
        active = np.nonzero(steps_of >= t)[0]
        mask = np.zeros(len(q), dtype=bool)
        mask[active] = True
        level = base[active] + t * step / REFINE
        G = gravity_vectors(level, r_all[active]) * GRAVITY_M_S2
        qa, ok, _ = equilibrium(hand.tree, G, *params, q0=path.predict(q, mask, level))
        if not ok.all():
            raise RelaxedHandError("The static equilibrium did not converge in a refined cell.")
        q[active] = qa
        path.advance(q, mask, level)
        if progress is not None:
            progress((t + 1) / (steps_of.max() + 1))
        # Store this fine row into every cell of every run it belongs to.
        for n, (col, k0, k1) in enumerate(runs):
            if t > (k1 - k0 + 1) * REFINE:
                continue
            block = q[n * width : (n + 1) * width]
            cell, j = divmod(t, REFINE)
            if k0 + cell <= k1:
                sub[index[(k0 + cell, col)], j] = block
            if j == 0 and cell > 0:
                sub[index[(k0 + cell - 1, col)], REFINE] = block
    return sub


def sample_static(hand, step_deg=2.0, progress=None):
    """Grid by static equilibrium: (inclination, rotation, q, refined cells, refined q)."""
    inc, rot = grid_axes(step_deg)
    Q = _march_rows(hand, inc, rot, progress, share=0.85)
    cells = jump_cells(Q)
    sub = _refine(hand, Q, inc, rot, cells, None if progress is None else (lambda f: progress(0.85 + 0.15 * f)))
    if progress is not None:
        progress(1.0)
    I, R = np.meshgrid(inc, rot, indexing="ij")
    return I.copy(), R.copy(), Q, cells, sub


def sweep_trajectory(rotation, forearm_length, seconds=SWEEP_SECONDS, rate=100.0):
    """Keys of one sweep: times, wrist positions, forearm quaternions.

    The elbow stays at the origin; the forearm turns in a vertical plane from
    hanging straight down to pointing straight up with a smooth (cosine) speed
    profile, its axial rotation set at every key to hold ``rotation``.  The
    sweep ends at the poles rather than crossing them: holding a rotation
    through a pole would take an instant half-turn about the arm.
    """
    from .rotations import matrix_to_quat

    n = int(seconds * rate) + 1
    t = np.linspace(0.0, seconds, n)
    inclination = -0.5 * math.pi * np.cos(math.pi * t / seconds)
    R = forearm_rotation(inclination, np.full(n, rotation))
    pos = forearm_length * R[:, :, 0]
    return t, pos, matrix_to_quat(R)


def sample_sweep(hand, step_deg=2.0, progress=None, seconds=SWEEP_SECONDS):
    """Grid by the paper's sweeps; actual (measured) orientations are stored."""
    from .dynamics import run_driven

    inc, rot = grid_axes(step_deg)
    n_i, n_r = len(inc), len(rot)
    I = np.empty((n_i, n_r))
    Rg = np.empty((n_i, n_r))
    Q = np.empty((n_i, n_r, N_DOF))
    for c, r in enumerate(rot):
        t, pos, quat = sweep_trajectory(r, hand.geometry.forearm_length, seconds)
        _, q_hist, R_hist = run_driven(hand, t, pos, quat, record_frames=True)
        a_inc, a_rot = orientation(R_hist)
        # Store the sample where the *actual* inclination passes each row.
        rising = np.maximum.accumulate(a_inc)
        for i, target in enumerate(inc):
            k = min(max(int(np.searchsorted(rising, target)), 1), len(a_inc) - 1)
            span = a_inc[k] - a_inc[k - 1]
            w = 0.0 if span <= 0 else float(np.clip((target - a_inc[k - 1]) / span, 0.0, 1.0))
            I[i, c] = (1 - w) * a_inc[k - 1] + w * a_inc[k]
            d_rot = math.remainder(a_rot[k] - a_rot[k - 1], 2 * math.pi)
            Rg[i, c] = math.remainder(a_rot[k - 1] + w * d_rot, 2 * math.pi)
            Q[i, c] = (1 - w) * q_hist[k - 1] + w * q_hist[k]
        if progress is not None:
            progress((c + 1) / n_r)
    # At the poles rotation is undefined (and the pose does not depend on it).
    Rg[0, :] = Rg[-1, :] = rot
    I[0, :], I[-1, :] = inc[0], inc[-1]
    return I, Rg, Q


def sample(hand, method="static", rotation_step_deg=2.0, progress=None):
    """Build a :class:`KinematicModel` of a tuned hand ('static' or 'sweep')."""
    from .kinematic_model import KinematicModel

    t0 = time.perf_counter()
    cells, sub = np.zeros((0, 2), dtype=int), np.zeros((0, REFINE + 1, REFINE + 1, N_DOF))
    if method == "static":
        I, R, Q, cells, sub = sample_static(hand, rotation_step_deg, progress)
    elif method == "sweep":
        I, R, Q = sample_sweep(hand, rotation_step_deg, progress)
    else:
        raise RelaxedHandError(f"The sampler must be 'static' or 'sweep', not {method!r}.")
    if not np.all(np.isfinite(Q)):
        raise RelaxedHandError("The sampled grid contains non-finite angles.")
    return KinematicModel(
        hand=hand,
        inclinations=I,
        rotations=R,
        angles=Q,
        refined_cells=cells,
        refined_angles=sub,
        step_deg=float(rotation_step_deg),
        sampler=method,
        build_seconds=time.perf_counter() - t0,
    )
