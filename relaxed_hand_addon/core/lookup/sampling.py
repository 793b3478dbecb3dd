"""Sampling the relaxed hand over all forearm orientations (paper 4.1) into a grid.

Rows are inclinations from -90 to +90 degrees, columns rotations from -180
(inclusive) to +180 (exclusive), both at ``rotation_step_deg``.  Two samplers
fill the same grid:

* ``static``: the exact static equilibrium at each grid point (physics/statics.py;
  along the paper's sweep path where the hand is bistable), climbed row by
  row up from the hanging pole exactly as the steady state is
  (folds/branches.py).  Grid strips across which the pose snaps between branches
  get fine columns of their own (folds/fold_columns.py).
* ``sweep``: the paper's procedure: for each rotation column an 8 s simulated
  sweep of the forearm from hanging down (slightly behind the body) to
  pointing up (leaning back), the axial rotation adjusted every step to hold
  the column's rotation; the actual inclination, rotation and the 23 DOFs are
  stored when the arm passes each row.
"""

from __future__ import annotations

import math
import time
from typing import Callable, Optional

import numpy as np

from ..blas_threads import one_blas_thread
from ..hand.dofs import N_DOF
from ..errors import RelaxedHandError
from ..forearm import forearm_rotation, orientation
from .fine_columns import FoldColumns
from .kinematic_model import KinematicModel
from ..tuning.tuned_hand import TunedHand
from .grid import grid_axes
from ..physics.relaxed import climb_rows

SWEEP_SECONDS = 8.0


def _march_rows(hand, incs, rots, progress=None, share=1.0):
    """Steady states on a (len(incs), len(rots)) grid by climbing each column.

    The climb passes through the same levels as branches.swept_poses (every
    multiple of CONTINUATION_STEP) as well as the grid's own rows, so each
    column follows the branches the steady state does.  Folds are not located
    here: the strips around a column that jumped get fine columns that locate
    them (folds/fold_columns.py).  Returns the poses and, per column, the
    inclinations at the top of each step that jumped.
    """
    from ..folds.branches import Continuation, Snaps, Solver, climb, climb_levels

    levels = [float(v) for v in climb_levels(incs)]
    n_r = len(rots)
    Q = np.empty((len(incs), n_r, N_DOF))
    rows = {round(float(x), 12): i for i, x in enumerate(incs)}
    solve = Solver.of_hand(hand, rots)
    everyone = np.arange(n_r)
    start = np.broadcast_to(np.asarray(hand.set_points, dtype=float), (n_r, N_DOF))
    q, ok = solve(everyone, np.full(n_r, levels[0]), start)
    path = Continuation(n_r)
    path.advance(q, everyone, np.full(n_r, levels[0]))
    snaps = Snaps()
    for n, level in enumerate(levels):
        if n > 0:
            ok = climb(solve, q, everyone, np.full(n_r, levels[n - 1]), np.full(n_r, level), path, snaps, locate=False)
        if not ok.all():
            raise RelaxedHandError(f"The static equilibrium did not converge at inclination {math.degrees(level):.0f} deg.")
        if level in rows:
            Q[rows[level]] = q
        if progress is not None:
            progress(share * (n + 1) / len(levels))
    folds = [[] for _ in range(n_r)]
    for m, hi in zip(snaps.member, snaps.hi):
        folds[m].append(hi)
    return Q, folds


def sample_static(hand, step_deg=2.0, progress=None):
    """Grid by static equilibrium: (inclination, rotation, q, fine columns across snaps).

    A hand with one rest pose per orientation (the physiological model) has no
    snap: its rows are solved directly, with no fold tracking and no fine column."""
    inc, rot = grid_axes(step_deg)
    if hand.passive == "physiological":
        Q, ok = climb_rows(hand, inc, rot, progress)
        if not ok:
            raise RelaxedHandError("The static equilibrium did not converge somewhere on the grid.")
        I, R = np.meshgrid(inc, rot, indexing="ij")
        return I.copy(), R.copy(), Q, FoldColumns.empty()
    from ..folds import fold_columns  # the paper's bistable hand only: the default path never imports it

    Q, folds = _march_rows(hand, inc, rot, progress, share=0.7)
    fine = fold_columns.build(hand, inc, rot, Q, folds, None if progress is None else (lambda f: progress(0.7 + 0.3 * f)))
    if progress is not None:
        progress(1.0)
    I, R = np.meshgrid(inc, rot, indexing="ij")
    return I.copy(), R.copy(), Q, fine


def sweep_trajectory(rotation, forearm_length, seconds=SWEEP_SECONDS, rate=100.0):
    """Keys of one sweep: times, wrist positions, forearm quaternions.

    The elbow stays at the origin; the forearm turns in a vertical plane from
    hanging straight down to pointing straight up with a smooth (cosine) speed
    profile, its axial rotation set at every key to hold ``rotation``.  The
    sweep ends at the poles rather than crossing them: holding a rotation
    through a pole would take an instant half-turn about the arm.
    """
    from ..rotations import matrix_to_quat

    n = int(seconds * rate) + 1
    t = np.linspace(0.0, seconds, n)
    inclination = -0.5 * math.pi * np.cos(math.pi * t / seconds)
    R = forearm_rotation(inclination, np.full(n, rotation))
    pos = forearm_length * R[:, :, 0]
    return t, pos, matrix_to_quat(R)


def sample_sweep(hand, step_deg=2.0, progress=None, seconds=SWEEP_SECONDS):
    """Grid by the paper's sweeps; actual (measured) orientations are stored."""
    from ..physics.dynamics import run_driven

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


@one_blas_thread
def sample(hand: TunedHand, method: str = "static", rotation_step_deg: float = 2.0,
           progress: Optional[Callable[[float], None]] = None) -> KinematicModel:
    """Build a :class:`KinematicModel` of a tuned hand by the 'static' sampler (the equilibrium
    at every grid node) or the paper's 'sweep'; ``progress(fraction)`` as it goes."""

    t0 = time.perf_counter()
    fine = FoldColumns.empty()
    if method == "static":
        I, R, Q, fine = sample_static(hand, rotation_step_deg, progress)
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
        fine=fine,
        step_deg=float(rotation_step_deg),
        sampler=method,
        build_seconds=time.perf_counter() - t0,
    )
