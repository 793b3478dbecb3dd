"""Fine columns across the snaps of a bistable hand: where the grid alone would blur a jump.

Where the relaxed pose snaps between branches (a raised, palm-up forearm),
bilinear interpolation across the 2-degree grid would average a curled and
an uncurled finger, and the lower branch steepens like a square root just
before its fold.  So the static sampler resamples every grid strip (two
neighbouring columns) that holds a snap with FINE_COLUMNS columns of its
own, each climbed exactly as the steady state is (branches.climb), keeping
for each column:

* nodes along the inclination: the grid rows, poses closing in on each fold
  from below (where the branch steepens) and the poses on both sides of it;
* its folds (the inclination where a branch ends) and, for each, the group of
  DOFs that jumps most (to pair the folds of neighbouring columns).

Where two neighbouring fine columns disagree on their folds, columns are
added between them until they agree (or MAX_SPLITS halvings).

The columns' arrays and their reading at lookup time live with the kinematic
model (:mod:`..lookup.fine_columns`); this module builds them, and only the
paper's model's sampler imports it.
"""

import math

import numpy as np

from .branches import FOLD_TOLERANCE, JUMP_RAD, Continuation, Snaps, Solver, climb, climb_levels, resolve_steps
from ..hand.dofs import DOF_NAMES, FINGERS, N_DOF
from ..errors import RelaxedHandError
from ..lookup.fine_columns import PAD, FoldColumns, same_folds

FINE_COLUMNS = 5  # per strip at first, both grid columns included: 4 sub-strips
# Where two neighbouring fine columns meet different folds (fingers snapping
# together in one and apart in the other), a column is added between them,
# halving the gap, up to this many times.  Each halving only narrows the band
# (in rotation) where the lookup may read one side of a fold wrongly close to
# it, yet costs as much as a quarter of the build (its columns are the ones
# with most folds): measured, accuracy at random orientations was the same
# with one halving as with three, and 0.1 degree either side of 80 folds 156
# of 160 points were within 1 degree (160 with three).
MAX_SPLITS = 1
# Rows of the grid kept fine below the lowest and above the highest snap of a strip.
MARGIN_ROWS = 2
# A stretch of a column between nodes is halved while its pose changes by
# more than REFINE_CHANGE_RAD across it and its midpoint is more than
# REFINE_ERROR_RAD from the straight line (the lower branch steepens like a
# square root into its fold).
REFINE_CHANGE_RAD = math.radians(2.0)
REFINE_ERROR_RAD = math.radians(0.4)
MAX_REFINE_ROUNDS = 12
# A stretch whose cubic Hermite midpoint lies within this fraction of
# REFINE_ERROR_RAD of the chord's is not solved (the chord is good there).
REFINE_SKIP_FRACTION = 0.5
MIN_NODE_GAP = 1e-6  # rad
# A speculative climb (see _climb_columns) stands where its resolved step lands this close.
SPECULATION_MATCH_RAD = 1e-5
# Group of each DOF, for pairing folds: wrist, thumb, index, middle, ring, little.
_GROUP_NAMES = ("wrist", "thumb") + FINGERS
_GROUP_OF_DOF = np.array([_GROUP_NAMES.index(name.split("_", 1)[0]) for name in DOF_NAMES])


def signature(q_lo, q_hi):
    """The group of DOFs that jumps most at a fold."""
    jump = np.abs(np.asarray(q_hi) - np.asarray(q_lo))
    per_group = np.array([jump[_GROUP_OF_DOF == k].max() for k in range(len(_GROUP_NAMES))])
    return int(np.argmax(per_group))


def strips_to_refine(inc, Q, snaps_by_column):
    """(S, 3) [column, first row, last row] of the grid strips that hold a snap or a jump."""
    n_i, n_r = Q.shape[:2]
    step = inc[1] - inc[0]
    rows_of = [[] for _ in range(n_r)]
    for c, folds in enumerate(snaps_by_column):
        for f in folds:
            k = int(np.clip(math.floor((f - inc[0]) / step), 0, n_i - 2))
            rows_of[c].append(k)
            rows_of[(c - 1) % n_r].append(k)  # column c is the right edge of strip c-1
    Qx = np.concatenate([Q, Q[:, :1]], axis=1)
    corners = np.stack([Qx[:-1, :-1], Qx[:-1, 1:], Qx[1:, :-1], Qx[1:, 1:]])
    spread = np.max(np.max(corners, axis=0) - np.min(corners, axis=0), axis=-1)
    # Corners this far apart hold a jump even where no column climb saw one
    # (the branches part between two columns).
    for k, c in np.argwhere(spread > JUMP_RAD):
        rows_of[c].append(int(k))
    out = []
    for c, rows in enumerate(rows_of):
        if rows:
            out.append((c, max(0, min(rows) - MARGIN_ROWS), min(n_i - 1, max(rows) + 1 + MARGIN_ROWS)))
    return np.array(out, dtype=np.intp).reshape(-1, 3)


def build(hand, inc, rot, Q, snaps_by_column, progress=None):
    """The fine columns of a static grid (inc, rot axes; Q its poses; folds seen per column)."""
    strips = strips_to_refine(inc, Q, snaps_by_column)
    if len(strips) == 0:
        return FoldColumns.empty()
    n_r = len(rot)
    step = inc[1] - inc[0]
    # A grid column at the edge of two strips is climbed (and refined) once,
    # over the rows of both; each strip keeps the part inside its own rows.
    edge_rows = {}
    for c, k0, k1 in strips:
        for g in (c, (c + 1) % n_r):
            lo, hi = edge_rows.get(g, (k0, k1))
            edge_rows[g] = (min(lo, k0), max(hi, k1))

    def spec(s, f):  # the climb behind fine column f of strip s: (grid column, fraction, rows)
        c, k0, k1 = (int(v) for v in strips[s])
        if f in (0.0, 1.0):
            g = c if f == 0.0 else (c + 1) % n_r
            return (g, 0.0) + edge_rows[g]
        return (c, float(f), k0, k1)

    def mine(s, f, result):  # the nodes and folds of a climb inside strip s's rows
        lo, hi = inc[strips[s, 1]] - 1e-12, inc[strips[s, 2]] + 1e-12
        nodes, folds = result
        return [p for p in nodes if lo <= p[0] <= hi], [fd for fd in folds if lo < fd[0] <= hi]

    # Per strip, the fractions (0..1 across the strip) of its fine columns and their climbs.
    fractions = [list(np.linspace(0.0, 1.0, FINE_COLUMNS)) for _ in strips]
    climbed = {}
    todo = [(s, f) for s in range(len(strips)) for f in fractions[s]]
    for round_ in range(MAX_SPLITS + 1):
        climbed.update(_climb_columns(hand, inc, rot, Q, sorted({spec(s, f) for s, f in todo})))
        if progress is not None:
            progress(0.8 * (round_ + 1) / (MAX_SPLITS + 1))
        if round_ == MAX_SPLITS:
            break
        todo = []
        for s in range(len(strips)):
            fr = fractions[s]
            folds = [_fold_rows(mine(s, f, climbed[spec(s, f)])) for f in fr]
            new = [0.5 * (a + b) for a, b, fa, fb in zip(fr[:-1], fr[1:], folds[:-1], folds[1:])
                   if not same_folds(*fa, *fb)]
            todo += [(s, f) for f in new]
            fractions[s] = sorted(fr + new)
        if not todo:
            break
    members = [(s, f) for s in range(len(strips)) for f in fractions[s]]
    keys = [spec(s, f) for s, f in members]
    specs = sorted(set(keys))
    solve = Solver.of_hand(hand, np.array([rot[c] + step * f for c, f, _, _ in specs]))
    refined = _refine_nodes(solve, [climbed[k][0] for k in specs], [[hi for hi, _ in climbed[k][1]] for k in specs])
    refined = dict(zip(specs, refined))
    if progress is not None:
        progress(0.95)
    columns = [mine(s, f, (refined[k], climbed[k][1])) for (s, f), k in zip(members, keys)]
    rotations = np.array([rot[strips[s, 0]] + step * f for s, f in members])
    counts = np.array([len(fr) for fr in fractions])
    table = np.column_stack([strips, np.concatenate([[0], np.cumsum(counts)[:-1]]), counts])
    return _assemble(table, rotations, [n for n, _ in columns], [fd for _, fd in columns])


def _fold_rows(climb_result):
    folds = climb_result[1]
    E = max(1, len(folds))
    f = np.full(E, PAD)
    sg = np.full(E, -1)
    for e, (hi, sig) in enumerate(folds):
        f[e], sg[e] = hi, sig
    return f, sg


def _climb_columns(hand, inc, rot, Q, todo):
    """Climb the columns ``todo``, each (grid column, fraction toward the next, first
    row, last row), through those rows.

    Each column climbs exactly as the steady state does (branches.climb), but
    speculatively: a step that needs its fold located goes on from the long
    step's pose and is recorded; all recorded steps of all columns are then
    resolved in one batch (branches.resolve_steps), and a column whose
    resolved pose differs from its speculation climbs again from there.
    Returns {column: (nodes [(inclination, pose)], folds [(inclination, signature)])}.
    """
    if not todo:
        return {}
    n_r = len(rot)
    step = inc[1] - inc[0]
    col = np.array([c for c, _, _, _ in todo], dtype=np.intp)
    frac = np.array([f for _, f, _, _ in todo])
    k0 = np.array([k for _, _, k, _ in todo], dtype=np.intp)
    k1 = np.array([k for _, _, _, k in todo], dtype=np.intp)
    members = len(todo)
    w = frac[:, None]
    q = (1 - w) * Q[k0, col] + w * Q[k0, (col + 1) % n_r]
    solve = Solver.of_hand(hand, rot[col] + step * frac)
    everyone = np.arange(members)
    q, ok = solve(everyone, inc[k0], q)
    if not ok.all():
        raise RelaxedHandError("The static equilibrium did not converge in a fine column.")
    rows = set(np.round(inc, 12).tolist())
    history = [[(float(inc[k0[m]]), q[m].copy())] for m in range(members)]
    snaps = Snaps()
    restart, start_level, start_q = everyone, inc[k0].copy(), q
    while len(restart):
        seen, steps = _speculate(solve, climb_levels(inc), restart, start_level, start_q, inc[k1], rows)
        cut = {}  # member -> (level, pose) of its first step that the speculation got wrong
        found = Snaps()
        if steps:
            m_s, lo_s, hi_s, q_lo_s, x_s = (np.concatenate(parts) for parts in zip(*steps))
            final, ok = resolve_steps(solve, m_s, lo_s, hi_s, q_lo_s, x_s, found, FOLD_TOLERANCE)
            if not ok.all():
                raise RelaxedHandError("The static equilibrium did not converge in a fine column.")
            for r in np.nonzero(np.max(np.abs(final - x_s), axis=1) > SPECULATION_MATCH_RAD)[0]:
                m = int(m_s[r])
                if m not in cut or hi_s[r] < cut[m][0]:
                    cut[m] = (float(hi_s[r]), final[r].copy())
        for m, level, pose in seen:
            if m not in cut or level < cut[m][0] - 1e-12:
                history[m].append((level, pose))
        for m, (level, pose) in cut.items():
            if round(level, 12) in rows:
                history[m].append((level, pose))
        for k, m in enumerate(found.member):
            if m not in cut or found.hi[k] <= cut[m][0] + 1e-12:
                snaps.add(*found.record(k))
        restart = np.array(sorted(cut), dtype=np.intp)
        start_level = start_level.copy()
        start_q = start_q.copy()
        for m in restart:
            start_level[m], start_q[m] = cut[m]
    folds = [[] for _ in range(members)]
    for k, m in enumerate(snaps.member):
        history[m].extend(snaps.approach[k])
        history[m].append((snaps.lo[k], snaps.q_lo[k]))
        history[m].append((snaps.hi[k], snaps.q_hi[k]))
        folds[m].append((snaps.hi[k], signature(snaps.q_lo[k], snaps.q_hi[k])))
    return {todo[m]: (history[m], sorted(folds[m])) for m in range(members)}


def _speculate(solve, levels, members, start_level, start_q, top, rows):
    """Climb ``members`` from (start_level, start_q) (indexed by solver member) up to ``top``,
    deferring every step that needs a fold located.  Returns (row poses [(member, level,
    pose)], deferred steps as branches.climb records them)."""
    q = np.array(start_q, dtype=float)
    current = np.full(len(q), np.inf)
    current[members] = start_level[members]
    path = Continuation(len(q))
    path.advance(q, members, current[members])
    seen, steps = [], []
    lowest, highest = current[members].min(), top[members].max()
    for level in levels[(levels > lowest + 1e-12) & (levels <= highest + 1e-12)]:
        moving = np.nonzero((current < level - 1e-12) & (top >= level - 1e-12))[0]
        if len(moving) == 0:
            continue
        ok = climb(solve, q, moving, current[moving], np.full(len(moving), level), path, deferred=steps)
        if not ok.all():
            raise RelaxedHandError("The static equilibrium did not converge in a fine column.")
        current[moving] = level
        if round(float(level), 12) in rows:
            seen += [(int(m), float(level), q[m].copy()) for m in moving]
    return seen, steps


def _refine_nodes(solve, nodes, folds):
    """Bisect every stretch of a column where its pose changes fast until linear interpolation holds.

    ``nodes[m]``: sorted (inclination, pose) of member m; ``folds[m]`` its fold
    inclinations.  Returns the refined node lists.  Each round solves the
    midpoints of all stretches still in question in one batch.
    """
    nodes = [sorted(n, key=lambda p: p[0]) for n in nodes]
    fold_at = [np.array(sorted(f)) for f in folds]

    def worth_halving(a, b):  # nodes (inclination, pose): the pose changes fast over a real gap
        return np.max(np.abs(b[1] - a[1])) > REFINE_CHANGE_RAD and b[0] - a[0] > 4 * MIN_NODE_GAP

    def stretches(m, pts):
        seg = [int(np.sum(fold_at[m] <= lv + 1e-15)) for lv, _ in pts]
        return [(pts[k], pts[k + 1]) for k in range(len(pts) - 1)
                if seg[k] == seg[k + 1] and worth_halving(pts[k], pts[k + 1])]

    work = [(m, a, b) for m, pts in enumerate(nodes) for a, b in stretches(m, pts)]
    slope = {}  # id(node) -> dq/d(inclination), computed for the nodes that end a stretch
    for _ in range(MAX_REFINE_ROUNDS):
        if not work:
            break
        member = np.array([m for m, _, _ in work])
        need = {id(p): (m, p) for m, a, b in work for p in (a, b) if id(p) not in slope}
        if need:
            mm = np.array([m for m, _ in need.values()])
            t = solve.tangents(mm, np.array([p[0] for _, p in need.values()]), np.array([p[1] for _, p in need.values()]))
            slope.update(zip(need.keys(), t))
        la = np.array([a[0] for _, a, _ in work])
        lb = np.array([b[0] for _, _, b in work])
        qa = np.array([a[1] for _, a, _ in work])
        qb = np.array([b[1] for _, _, b in work])
        mid = 0.5 * (la + lb)
        guess = 0.5 * (qa + qb)
        # Start Newton from the cubic Hermite midpoint (the ends' slopes), unless
        # a slope is steep beyond the stretch itself (a fold's square root).
        ta = np.array([slope[id(a)] for _, a, _ in work])
        tb = np.array([slope[id(b)] for _, _, b in work])
        bend = (lb - la)[:, None] / 8.0 * (ta - tb)
        size = np.max(np.abs(np.nan_to_num(bend, nan=np.inf)), axis=1)
        tame = size < 0.5 * np.max(np.abs(qb - qa), axis=1)
        # Where the cubic through both ends barely leaves the chord, the chord is
        # already good to REFINE_ERROR_RAD: nothing to solve there.
        flat = tame & (size < REFINE_SKIP_FRACTION * REFINE_ERROR_RAD)
        if flat.all():
            break
        keep = np.nonzero(~flat)[0]
        work = [work[n] for n in keep]
        member, mid, guess, bend, tame, qa, qb = (v[keep] for v in (member, mid, guess, bend, tame, qa, qb))
        y, ok, y_slope = solve(member, mid, np.where(tame[:, None], guess + np.nan_to_num(bend), guess),
                               with_tangents=True)
        margin = math.radians(5.0)
        on_branch = ok & np.all((y > np.minimum(qa, qb) - margin) & (y < np.maximum(qa, qb) + margin), axis=1)
        error = np.max(np.abs(y - guess), axis=1)
        nxt = []
        for n in np.nonzero(on_branch)[0]:
            m = member[n]
            p = (float(mid[n]), y[n].copy())
            nodes[m].append(p)
            slope[id(p)] = y_slope[n]
            if error[n] > REFINE_ERROR_RAD:
                nxt += [(m, a, b) for a, b in ((work[n][1], p), (p, work[n][2])) if worth_halving(a, b)]
        work = nxt
    return nodes


def _assemble(strips, rotations, nodes, folds):
    G = len(rotations)
    E = max(1, max(len(f) for f in folds))
    cleaned = []
    N = 1
    for m in range(G):
        fold_at = np.array([f for f, _ in folds[m]])
        out = []
        for lv, qq in sorted(nodes[m], key=lambda p: p[0]):
            seg = int(np.sum(fold_at <= lv + 1e-15))
            if out and abs(lv - out[-1][0]) < MIN_NODE_GAP and seg == out[-1][2]:
                continue
            out.append((lv, qq, seg))
        cleaned.append(out)
        N = max(N, len(out))
    inclinations = np.full((G, N), PAD)
    angles = np.zeros((G, N, N_DOF))
    segments = np.zeros((G, N), dtype=np.intp)
    fold_arr = np.full((G, E), PAD)
    sig_arr = np.full((G, E), -1, dtype=np.intp)
    for m, out in enumerate(cleaned):
        for n, (lv, qq, seg) in enumerate(out):
            inclinations[m, n], angles[m, n], segments[m, n] = lv, qq, seg
        angles[m, len(out):] = out[-1][1]
        segments[m, len(out):] = out[-1][2]
        for e, (f, sg) in enumerate(folds[m]):
            fold_arr[m, e], sig_arr[m, e] = f, sg
    return FoldColumns(strips=strips, rotations=rotations, inclinations=inclinations, angles=angles,
                       segments=segments, folds=fold_arr, signatures=sig_arr)
