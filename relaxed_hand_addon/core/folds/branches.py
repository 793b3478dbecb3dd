"""Following one branch of static equilibria up in inclination, with its folds located.

The tuned hand of the paper is bistable for a raised, palm-up forearm: a
finger either rests fallen back on its limits or flops forward, curled.
Raising the forearm at a fixed rotation (the paper's sweep, done
quasi-statically), the hand stays on its branch until that branch ends at a
fold and then snaps to the other one.  ``climb`` moves a batch of poses up
to new inclinations along their branches; where a solve lands far from the
prediction it bisects the step until the fold is bracketed (to
BRANCH_TOLERANCE for the branch decision, FOLD_TOLERANCE where folds are
stored), so the snap happens where the branch really ends, not where one
Newton step happened to leave its basin.  The steady state
(:func:`swept_poses`) and the static sampler share this code, so they
snap at the same inclinations.
"""

import math
import os
import threading
from dataclasses import dataclass, field

import numpy as np

from ..hand.dofs import N_DOF
from ..forearm import gravity_vector_rates, gravity_vectors
from ..hand.paper_data import GRAVITY_M_S2
from ..physics.statics import MAX_ITERATIONS, equilibrium, tangents

# The relaxed pose of an orientation is reached along the paper's sweep:
# from the hanging hand, raising the forearm at constant rotation through
# inclinations at this spacing.
CONTINUATION_STEP = math.radians(2.0)
# A solve this far from its prediction may have left its branch: bisect.
DETECT_RAD = math.radians(3.0)
# A bracketed change larger than this is a snap (a fold), not a steep slope.
SNAP_RAD = math.radians(1.0)
# Without locating folds, a whole step that changes the pose this much jumped.
JUMP_RAD = math.radians(8.0)
# The climb needs only the branch at each target (checked exactly there);
# the fine columns also store where each fold lies, to this precision.
BRANCH_TOLERANCE = math.radians(0.1)
FOLD_TOLERANCE = 1e-4  # rad (about 0.006 degree)
MAX_SNAPS_PER_STEP = 8
# A step whose solve stalled (crossing a snap, Newton steps get short where the Hessian is
# indefinite) is solved again from the member's last pose with this budget: it is rare, so cheap.
RETRY_ITERATIONS = 1000
# A step with no history to extrapolate starts from the equilibrium's tangent
# unless that moves the pose farther than this over the step (near a fold the
# tangent grows without bound).
TANGENT_REACH_RAD = math.radians(15.0)
# A bisection's first probe this close (relative to the step's jump) to the
# middle of the step's chord says the step only crossed a steep stretch.
SMOOTH_FRACTION = 0.25
# A bisection probe only asks whether the branch still exists there: a solve
# that has not settled near the branch in this many Newton steps has left it.
PROBE_ITERATIONS = 6


@dataclass
class Snaps:
    """Folds met by a climb: member index, bracket (lo, hi), poses at both ends,
    and the lower-branch poses the bisection visited (member, inclination, pose)."""

    member: list = field(default_factory=list)
    lo: list = field(default_factory=list)
    hi: list = field(default_factory=list)
    q_lo: list = field(default_factory=list)
    q_hi: list = field(default_factory=list)
    approach: list = field(default_factory=list)

    def add(self, member, lo, hi, q_lo, q_hi, approach=()):
        """Record one fold (poses copied)."""
        self.member.append(int(member))
        self.lo.append(float(lo))
        self.hi.append(float(hi))
        self.q_lo.append(np.array(q_lo, dtype=float))
        self.q_hi.append(np.array(q_hi, dtype=float))
        self.approach.append(list(approach))

    def record(self, k):
        """Fold k's fields, in :meth:`add`'s order."""
        return self.member[k], self.lo[k], self.hi[k], self.q_lo[k], self.q_hi[k], self.approach[k]


class Solver:
    """Batched equilibria of one tuned hand at given rotations (one per member)."""

    def __init__(self, tree, params, rotations):
        self.tree = tree
        self.params = params  # set points, stiffness, ranges, limit mode, limit stiffness
        self.rotations = np.asarray(rotations, dtype=float)

    @classmethod
    def of_hand(cls, hand, rotations):
        params = (hand.set_points, hand.stiffness, hand.ranges, hand.limit_mode, hand.limit_stiffness)
        return cls(hand.tree, params, rotations)

    def __call__(self, members, levels, q0, max_iterations=MAX_ITERATIONS, radius=None, with_tangents=False):
        """(q, converged) at these members' levels, Newton from q0; with ``radius`` (N,), a
        member that moves farther than that from its q0 stops there, unconverged;
        ``with_tangents``: (q, converged, dq/d(inclination)) as :meth:`tangents` gives it."""
        def solve(m, lv, start, *r):
            G = gravity_vectors(lv, self.rotations[m]) * GRAVITY_M_S2
            bound = (start, r[0]) if r else None
            dG = gravity_vector_rates(lv, self.rotations[m]) * GRAVITY_M_S2 if with_tangents else None
            out = equilibrium(self.tree, G, *self.params, q0=start, max_iterations=max_iterations, bound=bound,
                              gravity_rate=dG)
            return (out[0], out[1], out[3]) if with_tangents else (out[0], out[1])

        batch = _batch(members, levels, q0)
        if radius is not None:
            batch += (np.broadcast_to(np.asarray(radius, dtype=float), batch[0].shape),)
        out = _in_parallel(solve, *batch)
        stalled = np.nonzero(~out[1])[0] if radius is None and max_iterations == MAX_ITERATIONS else []
        if len(stalled):
            # Newton went on from where each stalled member stopped, for longer (see RETRY_ITERATIONS).
            more = self(batch[0][stalled], batch[1][stalled], out[0][stalled], max_iterations=RETRY_ITERATIONS,
                        with_tangents=with_tangents)
            for whole, part in zip(out, more):
                whole[stalled] = part
        return out

    def tangents(self, members, levels, q):
        """dq/d(inclination) (N,23) of equilibria q at these members' levels (NaN at a fold)."""
        def slopes(m, lv, qq):
            r = self.rotations[m]
            G = gravity_vectors(lv, r) * GRAVITY_M_S2
            dG = gravity_vector_rates(lv, r) * GRAVITY_M_S2
            return (tangents(self.tree, qq, G, dG, *self.params),)

        return _in_parallel(slopes, *_batch(members, levels, q))[0]


def _batch(members, levels, q):
    members = np.atleast_1d(np.asarray(members, dtype=np.intp))
    n = len(members)
    levels = np.broadcast_to(np.asarray(levels, dtype=float), (n,))
    q = np.broadcast_to(np.asarray(q, dtype=float), (n, N_DOF))
    return members, levels, q


# Members are independent and numpy releases the GIL in its array loops, so a
# large batch is solved in a few threads at once (about 2x on two cores; the
# results are bitwise the same).  Below PARALLEL_MIN members per thread the
# per-call overhead, which holds the GIL, would eat the gain.
PARALLEL_MIN = 250
WORKERS = max(1, min(4, os.cpu_count() or 1))


def run_in_threads(tasks):
    """Results of the callables ``tasks``, the first in this thread and the rest in their own
    threads; the first exception raised by any of them is raised here."""
    results = [None] * len(tasks)
    errors = []

    def run(k):
        try:
            results[k] = tasks[k]()
        except BaseException as exc:  # re-raised in the caller's thread
            errors.append(exc)

    threads = [threading.Thread(target=run, args=(k,), daemon=True) for k in range(1, len(tasks))]
    for t in threads:
        t.start()
    run(0)
    for t in threads:
        t.join()
    if errors:
        raise errors[0]
    return results


def _in_parallel(fn, *batch):
    """fn(*batch) -> tuple of arrays, on chunks of the batch (arrays of one length) in threads, joined."""
    chunks = min(WORKERS, len(batch[0]) // PARALLEL_MIN)
    if chunks < 2:
        return fn(*batch)
    bounds = np.linspace(0, len(batch[0]), chunks + 1).astype(int)
    results = run_in_threads([lambda a=a, b=b: fn(*(x[a:b] for x in batch)) for a, b in zip(bounds[:-1], bounds[1:])])
    return tuple(np.concatenate(parts) for parts in zip(*results))


def _dist(a, b):
    return np.max(np.abs(a - b), axis=-1)


def _bracket(solve, m_idx, a, qa, b, x_up, jump, tolerance):
    """Bracket the end of each member's lower branch in [a, b] to ``tolerance`` by bisection.

    ``qa``: the branch's poses at ``a``; ``x_up``: the long step's result at
    ``b``; ``jump``: how far apart they are.  A probe solves from the last
    lower-branch pose and is "below" when it settles near it.  The first
    probe (the middle of the step) also tells a steep stretch from a fold:
    there the bracket is closed at once (a = b, on the long step's pose).
    Returns (a, qa, b, visited [(inclinations, poses, member positions)], steep (bool): the
    steps the first probe found to be a steep stretch, not a fold).
    """
    a, b, qa = a.copy(), b.copy(), qa.copy()
    visited = []
    first = True
    steep = np.zeros(len(a), dtype=bool)
    while np.max(b - a) > tolerance:
        wide = np.nonzero(b - a > tolerance)[0]
        x = 0.5 * (a[wide] + b[wide])
        # A probe farther from the branch than this has left it (the first probe
        # may settle halfway up a steep stretch, half a jump away).
        reach = (1.0 if first else 0.75) * jump[wide]
        y, settled = solve(m_idx[wide], x, qa[wide], PROBE_ITERATIONS, reach)
        below = settled & (_dist(y, qa[wide]) < 0.5 * jump[wide])
        smooth = np.zeros(len(wide), dtype=bool)
        if first:
            # Halfway up the step the pose is halfway between its ends: a
            # steep stretch of one branch, not a fold (nothing to bracket).
            smooth = settled & (_dist(y, 0.5 * (qa[wide] + x_up[wide])) < SMOOTH_FRACTION * jump[wide])
            steep[wide[smooth]] = True
            a[wide[smooth]] = b[wide[smooth]]
            qa[wide[smooth]] = x_up[wide[smooth]]
            below &= ~smooth
            first = False
        hit = wide[below]
        visited.append((x[below], y[below], hit))
        a[hit], qa[hit] = x[below], y[below]
        above = ~below & ~smooth
        b[wide[above]] = x[above]
    return a, qa, b, visited, steep


def climb(solve, q, members, levels, targets, path, snaps=None, tolerance=BRANCH_TOLERANCE, locate=True,
          deferred=None):
    """Move ``members`` (index array) from ``levels`` to ``targets`` along their branches.

    ``q``: (N, 23) poses of the whole batch, updated in place for ``members``.
    ``path``: the batch's :class:`Continuation` (its prediction; its history is
    reset wherever the prediction failed).  Steps whose solve lands far from
    the prediction are resolved by :func:`resolve_steps`, or, given a
    ``deferred`` list, recorded there as (members, levels, targets, start poses,
    long-step poses) and continued speculatively from the long step's pose
    (the fine columns resolve all of them in one batch afterwards).
    Returns (converged (len(members),) bool).
    """
    members = np.asarray(members, dtype=np.intp)
    targets = np.asarray(targets, dtype=float)
    start = q[members].copy()
    lo = np.asarray(levels, dtype=float).copy()
    pred = path.predict(q, members, targets)
    fresh = ~path.has_slope(members)
    if fresh.any():
        # No last step to extrapolate (a climb's first step, or the one after a
        # snap): follow the equilibrium's tangent instead, unless it moves the
        # pose farther than TANGENT_REACH_RAD over the step (close to a fold).
        d = solve.tangents(members[fresh], lo[fresh], start[fresh]) * (targets[fresh] - lo[fresh])[:, None]
        reach = np.max(np.abs(np.nan_to_num(d, nan=np.inf)), axis=1)
        pred[fresh] = start[fresh] + np.where((reach < TANGENT_REACH_RAD)[:, None], np.nan_to_num(d), 0.0)
    x, ok = solve(members, targets, pred)
    if not ok.all():
        # A prediction can land where Newton stalls (beside a fold, against a limit; seen on
        # small characters' hands): the step again from where the member stood, longer.
        bad = np.nonzero(~ok)[0]
        x_bad, ok_bad = solve(members[bad], targets[bad], start[bad], max_iterations=RETRY_ITERATIONS)
        x[bad[ok_bad]], ok[bad] = x_bad[ok_bad], ok_bad
    pending = np.nonzero(_dist(x, pred) > DETECT_RAD)[0]
    if not locate:
        # Only note the steps that jumped (whole steps, folds not located).
        pending = pending[_dist(x[pending], start[pending]) > JUMP_RAD]
        if snaps is not None:
            for k in pending:
                snaps.add(members[k], lo[k], targets[k], start[k], x[k])
    elif deferred is not None:
        if len(pending):
            deferred.append((members[pending], lo[pending], targets[pending], start[pending], x[pending].copy()))
            ok[pending] = True  # the resolution decides
    elif len(pending):
        x[pending], ok_p = resolve_steps(solve, members[pending], lo[pending], targets[pending], start[pending],
                                         x[pending], snaps, tolerance)
        ok[pending] = ok_p
    q[members] = x
    path.advance(q, members, targets)
    # A step that jumped (a snap) says nothing of the next one's slope; a steep
    # stretch's does (forgetting it there made every next step miss as well).
    path.forget(members[pending][_dist(x[pending], start[pending]) > JUMP_RAD])
    return ok


def resolve_steps(solve, m_idx, lo, targets, q_lo, x, snaps=None, tolerance=BRANCH_TOLERANCE):
    """The poses at ``targets`` of steps from (``lo``, ``q_lo``) whose long solve gave ``x``.

    Each step follows its branch: where the long step jumped, the end of the
    lower branch is bracketed (:func:`_bracket`); a snap is where it ends, and
    the step goes on from the other side (again, if it jumps again).  Folds
    go into ``snaps`` (member = the solver's member index).  Returns (poses, converged).
    """
    m_all = np.asarray(m_idx, dtype=np.intp)
    targets = np.asarray(targets, dtype=float)
    lo = np.asarray(lo, dtype=float).copy()
    q_lo = np.asarray(q_lo, dtype=float).copy()
    x = np.asarray(x, dtype=float).copy()
    ok = np.ones(len(m_all), dtype=bool)
    pending = np.arange(len(m_all))
    for _ in range(MAX_SNAPS_PER_STEP):
        if len(pending) == 0:
            break
        m_idx = m_all[pending]
        a, b = lo[pending], targets[pending]
        qa, x_up = q_lo[pending], x[pending]
        jump = _dist(x_up, qa)
        a, qa, b, visited, smooth = _bracket(solve, m_idx, a, qa, b, x_up, jump, tolerance)
        target = targets[pending]
        # Never bracketed below the target: the target itself decides (a solve
        # from a step below may stay on the branch the long step left).
        top = (b >= target) & ~smooth
        # One batch: the target from the branch (top), else the bracket's upper
        # end on the branch the long step found (a steep stretch: the target).
        qb, ok_b = solve(m_idx, np.where(top, target, b), np.where(top[:, None], qa, x_up))
        stays = top & (_dist(qb, qa) < 0.5 * jump)
        left = np.nonzero(top & ~stays)[0]
        # Past a snap go on from the bracket's upper end to the target.
        below = np.nonzero(~top & ~smooth)[0]
        redo = np.concatenate([left, below])
        if len(redo):
            start = np.concatenate([x_up[left], qb[below]])
            y_redo, ok_redo = solve(m_idx[redo], target[redo], start)
            qb[left], ok_b[left] = y_redo[:len(left)], ok_redo[:len(left)]
        snap = (_dist(qb, qa) > SNAP_RAD) & ~stays
        if snaps is not None:
            for n in np.nonzero(snap)[0]:
                snaps.add(m_idx[n], a[n], b[n], qa[n], qb[n],
                          [(float(lv[j]), yy[j].copy()) for lv, yy, pk in visited for j in np.nonzero(pk == n)[0]])
        y, ok_y = qb.copy(), ok_b.copy()
        if len(below):
            y[below], ok_y[below] = y_redo[len(left):], ok_redo[len(left):]
        x[pending] = y
        ok[pending] = ok_y
        lo[pending] = b
        q_lo[pending] = qb
        again = snap & (_dist(y, qb) > DETECT_RAD)
        pending = pending[again]
    return x, ok


def climb_levels(rows):
    """The levels a grid's columns climb through: every continuation level (the
    steady state's path) and the grid's own rows, up to the top row, sorted."""
    n_levels = int(round(math.pi / CONTINUATION_STEP))
    levels = np.union1d(np.round(-0.5 * math.pi + CONTINUATION_STEP * np.arange(n_levels + 1), 12), np.round(rows, 12))
    return levels[levels <= rows[-1] + 1e-12]


class Continuation:
    """Start poses for a march in inclination, extrapolated from the last poses:
    a parabola through the last three where there are three (the branch's
    curvature included, so Newton starts a step closer), else the last change
    scaled to the step (a secant)."""

    def __init__(self, n):
        self.last_q = None
        self.prev_q = None
        self.prev2_q = None
        self.prev2_level = np.full(n, np.nan)
        self.prev_level = np.full(n, np.nan)
        self.level = np.full(n, np.nan)

    def predict(self, q, which, target):
        start = q[which].copy()
        if self.prev_q is None:
            return start
        l0, l1, l2 = self.prev2_level[which], self.prev_level[which], self.level[which]
        t = np.asarray(target, dtype=float)
        secant = self.has_slope(which)
        scale = np.where(secant, (t - l2) / np.where(secant, l2 - l1, 1.0), 0.0)[:, None]
        out = start + scale * (self.last_q[which] - self.prev_q[which])
        parabola = secant & np.isfinite(l1 - l0) & (l1 - l0 > 1e-12)
        if parabola.any():
            k = np.nonzero(parabola)[0]
            a, b, c, x = l0[k], l1[k], l2[k], t[k] if t.ndim else t
            w0 = (x - b) * (x - c) / ((a - b) * (a - c))
            w1 = (x - a) * (x - c) / ((b - a) * (b - c))
            w2 = (x - a) * (x - b) / ((c - a) * (c - b))
            m = which[k]
            out[k] = w0[:, None] * self.prev2_q[m] + w1[:, None] * self.prev_q[m] + w2[:, None] * self.last_q[m]
        return out

    def advance(self, q_new, which, target):
        if self.last_q is None:
            self.last_q = q_new.copy()
            self.prev_q = q_new.copy()
            self.prev2_q = q_new.copy()
        self.prev2_q[which] = self.prev_q[which]
        self.prev_q[which] = self.last_q[which]
        self.last_q[which] = q_new[which]
        self.prev2_level[which] = self.prev_level[which]
        self.prev_level[which] = self.level[which]
        self.level[which] = target

    def has_slope(self, which):
        """(len(which),) bool: which of these members have a last step to extrapolate."""
        if self.prev_q is None:
            return np.zeros(len(which), dtype=bool)
        step_prev = self.level[which] - self.prev_level[which]
        return np.isfinite(step_prev) & (step_prev > 1e-12)

    def forget(self, which):
        """No extrapolation after a snap: the last changes do not carry over."""
        self.prev_level[which] = np.nan
        self.prev2_level[which] = np.nan


def swept_poses(tree, inclinations, rotations, set_points, stiffness, ranges, limit_mode="mujoco",
                  limit_stiffness=None):
    """Steady states (N,23) at N orientations, by continuation from hanging along the sweep path.

    Every point climbs from inclination -90 degrees through the multiples of
    CONTINUATION_STEP below its own inclination (at its own rotation), each
    step warm-started from the last and snapping only where its branch ends.
    Returns (q, converged).
    """
    inc = np.atleast_1d(np.asarray(inclinations, dtype=float))
    rot = np.atleast_1d(np.asarray(rotations, dtype=float))
    inc, rot = np.broadcast_arrays(inc, rot)
    inc, rot = inc.ravel(), rot.ravel()
    solve = Solver(tree, (set_points, stiffness, ranges, limit_mode, limit_stiffness), rot)
    n = len(inc)
    everyone = np.arange(n)
    level0 = np.full(n, -0.5 * math.pi)
    q, converged = solve(everyone, level0, np.broadcast_to(np.asarray(set_points, dtype=float), (n, N_DOF)))
    path = Continuation(n)
    path.advance(q, everyone, level0)
    level = level0[0]
    n_steps = int(round(math.pi / CONTINUATION_STEP))
    for k in range(1, n_steps + 1):
        moving = np.nonzero(inc > level + 1e-12)[0]
        if len(moving) == 0:
            break
        nxt = -0.5 * math.pi + k * CONTINUATION_STEP
        target = np.minimum(inc[moving], nxt)
        converged[moving] &= climb(solve, q, moving, np.full(len(moving), level), target, path)
        level = nxt
    return q, converged
