"""The relaxed pose of a hand with one rest pose per orientation (the physiological model).

Where the static equilibrium is unique there is no branch to follow and no
fold to locate: each pose is solved directly.  The solves still climb from the
hanging hand in ``STEP`` increments of inclination, each warm-started from the
pose below it (extrapolated along the last two), because a Newton solve
started near its answer takes three or four iterations where one started from
the set points takes a dozen; the climb also keeps the answer the one reached
along the paper's sampling path should a user's settings make a hand bistable
again (the default hand is tested for one rest pose everywhere).
"""

import math

import numpy as np

from ..forearm import gravity_vectors
from ..hand import paper_data
from .statics import equilibrium

STEP = math.radians(2.0)
RETRY_ITERATIONS = 200


def _solve(hand, G, start, previous, before=None):
    """Equilibria from a start extrapolated along the climb (a line through the last two
    poses, a parabola through the last three); members that do not converge are solved
    again from the last pose with a longer iteration budget."""
    args, kwargs = hand.statics_args()
    lo, hi = np.asarray(hand.ranges, dtype=float).T
    if previous is None:
        guess = start
    elif before is None:
        guess = np.clip(2.0 * start - previous, lo, hi)
    else:
        guess = np.clip(3.0 * (start - previous) + before, lo, hi)
    q, ok, _ = equilibrium(hand.tree, G, *args, q0=guess, **kwargs)
    if not ok.all():
        bad = np.nonzero(~ok)[0]
        q2, ok2, _ = equilibrium(hand.tree, G[bad], *args, q0=start[bad], max_iterations=RETRY_ITERATIONS, **kwargs)
        q[bad], ok[bad] = q2, ok2
    return q, ok


def climb_rows(hand, inclinations, rotations, progress=None):
    """Poses (len(inclinations), len(rotations), 23) on a grid whose rows rise from the
    hanging pole (inclinations ascending from -90 degrees); False where a solve failed."""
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
                           Q[i - 3] if i > 2 else None)
        ok_all &= bool(ok.all())
        Q[i] = q
        if progress is not None:
            progress((i + 1) / len(incs))
    return Q, ok_all


def relaxed_poses(hand, inclinations, rotations):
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
