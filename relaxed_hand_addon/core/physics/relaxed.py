"""The relaxed pose of a hand with one rest pose per orientation (the physiological model).

Where the static equilibrium is unique there is no branch to follow and no
fold to locate: each pose is solved directly.  The solves still climb from the
hanging hand in ``STEP`` increments of inclination, each warm-started from the
pose below it (extrapolated along the last two), because a Newton solve
started near its answer takes three or four iterations where one started from
the set points takes a dozen; the climb also keeps the answer the one reached
along the paper's sampling path should a user's settings make a hand bistable
again (the default hand is tested for one rest pose everywhere).

From such a start one Newton step is all most grid poses need: the grid
(:func:`climb_rows`) takes it unconfirmed where it is small and safe
(``GRID_STEP_LIMIT``), saving the evaluation that would confirm it, and
solves the rest in full.  Steady states (:func:`equilibrium_poses`), the
reference the grid is tested and benchmarked against, are always solved to
the solver's tolerance.
"""

import math

import numpy as np

from ..forearm import gravity_vectors
from ..hand import paper_data
from .statics import equilibrium, newton_polish

STEP = math.radians(2.0)
RETRY_ITERATIONS = 200
# The grid's poses end with one Newton step no evaluation confirms where it is below this (rad):
# see statics.newton_polish.  What error that leaves is about 8 times its square (measured on the
# default hand's 2-degree grid: at most 0.003 degree against every pose solved to the solver's
# tolerance, a thirtieth of the lookup's own interpolation error), for 38 % fewer instructions
# in the sampling (callgrind).
GRID_STEP_LIMIT = 3e-3


def _solve(hand, G, start, previous, before=None, step_limit=None):
    """Equilibria from a start extrapolated along the climb (a line through the last two
    poses, a parabola through the last three); members that do not converge are solved
    again from the last pose with a longer iteration budget.  ``step_limit``: members whose
    first Newton step is smaller end there (:func:`.statics.newton_polish`), unconfirmed."""
    args, kwargs = hand.statics_args()
    lo, hi = np.asarray(hand.ranges, dtype=float).T
    if previous is None:
        guess = start
    elif before is None:
        guess = np.clip(2.0 * start - previous, lo, hi)
    else:
        guess = np.clip(3.0 * (start - previous) + before, lo, hi)
    q0, todo = guess, np.arange(len(guess))
    if step_limit is not None and previous is not None:
        q, ok, q0 = newton_polish(hand.tree, G, *args, q0=guess, step_limit=step_limit, **kwargs)
        todo = np.nonzero(~ok)[0]
    else:
        q, ok = np.empty_like(guess), np.zeros(len(guess), dtype=bool)
    if len(todo):
        q[todo], ok[todo], _ = equilibrium(hand.tree, G[todo], *args, q0=q0[todo], **kwargs)
        bad = todo[~ok[todo]]
        if len(bad):
            q[bad], ok[bad], _ = equilibrium(hand.tree, G[bad], *args, q0=start[bad], max_iterations=RETRY_ITERATIONS,
                                             **kwargs)
    return q, ok


def climb_rows(hand, inclinations, rotations, progress=None, step_limit=GRID_STEP_LIMIT):
    """Poses (len(inclinations), len(rotations), 23) on a grid whose rows rise from the
    hanging pole (inclinations ascending from -90 degrees); False where a solve failed.
    ``step_limit``: see :func:`_solve` (None: every pose converged to the solver's tolerance)."""
    incs = np.asarray(inclinations, dtype=float)
    rots = np.asarray(rotations, dtype=float)
    Q = np.empty((len(incs), len(rots), len(hand.set_points)))
    ok_all = True
    start = np.broadcast_to(np.asarray(hand.set_points, dtype=float), (len(rots), Q.shape[2])).copy()
    for i, level in enumerate(incs):
        G = gravity_vectors(np.full(len(rots), level), rots) * paper_data.GRAVITY_M_S2
        if abs(abs(level) - 0.5 * math.pi) < 1e-12 and i == 0:
            # At the pole gravity is the same for every rotation: one solve serves the row.
            q1, ok = _solve(hand, G[:1], start[:1], None)
            q = np.repeat(q1, len(rots), axis=0)
        else:
            q, ok = _solve(hand, G, Q[i - 1] if i else start, Q[i - 2] if i > 1 else None,
                           Q[i - 3] if i > 2 else None, step_limit=step_limit)
        ok_all &= bool(ok.all())
        Q[i] = q
        if progress is not None:
            progress((i + 1) / len(incs))
    return Q, ok_all


def equilibrium_poses(hand, inclinations, rotations):
    """Relaxed poses (N,23) at N orientations and whether each converged (N,): each climbs
    from hanging at its own rotation in STEP increments, its last step to its own inclination."""
    inc = np.atleast_1d(np.asarray(inclinations, dtype=float))
    rot = np.atleast_1d(np.asarray(rotations, dtype=float))
    inc, rot = np.broadcast_arrays(inc, rot)
    n = len(inc)
    q = np.broadcast_to(np.asarray(hand.set_points, dtype=float), (n, len(hand.set_points))).copy()
    ok = np.ones(n, dtype=bool)
    previous = None
    level = -0.5 * math.pi
    while True:
        targets = np.minimum(inc, level)
        active = np.arange(n) if previous is None else np.nonzero(inc > level - STEP + 1e-12)[0]
        if len(active) == 0:
            break
        G = gravity_vectors(targets[active], rot[active]) * paper_data.GRAVITY_M_S2
        prev = None if previous is None else previous[active]
        q_new, ok_new = _solve(hand, G, q[active], prev)
        if previous is None:
            previous = q.copy()
        previous[active] = q[active]
        q[active], ok[active] = q_new, ok[active] & ok_new
        if level >= np.max(inc):
            break
        level += STEP
    return q, ok
