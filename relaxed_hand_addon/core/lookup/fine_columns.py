"""Fine columns: the part of a kinematic model that holds a bistable hand's snaps exactly.

Where the paper's hand snaps between branches (a raised, palm-up forearm), the grid alone would
blur the jump, so its sampler adds fine columns across those strips (built by
:mod:`..folds.fold_columns`).  This module holds what the lookup needs of them: the stored
arrays, their checks and tables, and the reading (:func:`evaluate`): it interpolates between two
fine columns on the query's side of the folds, the paired folds interpolated in rotation, the
query placed between them, each column read on that same branch, so nothing is averaged across
a snap.  A hand with one relaxed pose everywhere (the physiological model) has none.
"""

import bisect
import math
from dataclasses import dataclass

import numpy as np

from ..errors import RelaxedHandError
from ..hand.dofs import N_DOF

PAD = 10.0  # radians; pads inclinations and folds beyond any real value
# Within this distance of an interpolated fold, columns are read fold-aligned.
ALIGN_RAD = math.radians(1.0)


@dataclass(frozen=True)
class FoldColumns:
    """Fine columns of a grid: S strips holding G columns in all (N nodes, E folds at most)."""

    strips: np.ndarray  # (S, 5) int: grid column, first row, last row, first fine column, count
    rotations: np.ndarray  # (G,) actual rotation of each fine column, increasing within a strip
    inclinations: np.ndarray  # (G, N) node inclinations, increasing, padded with PAD
    angles: np.ndarray  # (G, N, 23)
    segments: np.ndarray  # (G, N) int: folds below each node
    folds: np.ndarray  # (G, E) fold inclinations, increasing, padded with PAD
    signatures: np.ndarray  # (G, E) int: group that jumps most at each fold, -1 pad

    ARRAYS = ("strips", "rotations", "inclinations", "angles", "segments", "folds", "signatures")

    @classmethod
    def empty(cls):
        return cls(np.zeros((0, 5), np.intp), np.zeros(0), np.zeros((0, 1)), np.zeros((0, 1, N_DOF)),
                   np.zeros((0, 1), np.intp), np.zeros((0, 1)), np.zeros((0, 1), np.intp))

    def check(self, n_rows, n_cols):
        """Raise RelaxedHandError unless the arrays are consistent with an n_rows x n_cols grid."""
        bad = RelaxedHandError("The kinematic model's fine columns are inconsistent.")
        if self.strips.ndim != 2 or self.strips.shape[1] != 5 or self.rotations.ndim != 1:
            raise bad
        G = len(self.rotations)
        N = self.inclinations.shape[-1]
        E = self.folds.shape[-1]
        shapes = {
            "inclinations": (G, N), "angles": (G, N, N_DOF), "segments": (G, N), "folds": (G, E),
            "signatures": (G, E),
        }
        if any(getattr(self, k).shape != v for k, v in shapes.items()):
            raise bad
        if len(self.strips) == 0:
            if G:
                raise bad
            return
        c, k0, k1, first, count = self.strips.T
        if c.min() < 0 or c.max() >= n_cols or k0.min() < 0 or k1.max() > n_rows - 1 or np.any(k1 <= k0):
            raise RelaxedHandError("The kinematic model's fine columns lie outside its grid.")
        if np.any(count < 2) or np.any(first != np.concatenate([[0], np.cumsum(count)[:-1]])) or count.sum() != G:
            raise bad
        for f, n in zip(first, count):
            if np.any(np.diff(self.rotations[f:f + n]) <= 0):
                raise bad
        if np.any(np.diff(self.inclinations, axis=-1) < 0) or np.any(np.diff(self.folds, axis=-1) < 0):
            raise RelaxedHandError("The kinematic model's fine columns are not in order.")
        if self.segments.min() < 0 or self.segments.max() > E:
            raise bad

    def tables(self, n_rows, n_cols):
        """Lookup tables (a dict) for :func:`evaluate`."""
        G, N = self.inclinations.shape
        E = self.folds.shape[-1]
        strip_map = np.full((n_rows - 1, n_cols), -1, dtype=np.intp)
        for s, (c, k0, k1, _, _) in enumerate(self.strips):
            strip_map[k0:k1, c] = s
        inc, seg = self.inclinations, self.segments
        n_folds = np.sum(self.folds < PAD - 1, axis=1)
        # First and last node of each segment (segments past a column's folds reuse its last).
        first = np.zeros((G, E + 1), dtype=np.intp)
        last = np.zeros((G, E + 1), dtype=np.intp)
        valid = inc < PAD - 1
        for g in range(G):
            for n in range(E + 1):
                idx = np.nonzero(valid[g] & (seg[g] == min(n, n_folds[g])))[0]
                first[g, n], last[g, n] = idx[0], idx[-1]
        paired = np.zeros(G, dtype=bool)  # column g with column g + 1
        strip_of = np.zeros(G, dtype=np.intp)
        for s, (_, _, _, f, n) in enumerate(self.strips):
            strip_of[f:f + n] = s
            for g in range(f, f + n - 1):
                paired[g] = same_folds(self.folds[g], self.signatures[g], self.folds[g + 1], self.signatures[g + 1])
        # Rotations within each strip, offset per strip so one sorted search finds the column.
        rot_key = strip_of * 4 * PAD + (self.rotations - self.rotations[self.strips[strip_of, 3]])
        # Plain lists for the one-query path (numpy calls on 1-element arrays cost more).
        fold_lists = [[float(f) for f in self.folds[g, : n_folds[g]]] for g in range(G)]
        return {
            "strip_map": strip_map,
            "strip_list": [(int(f), int(n), self.rotations[f:f + n].tolist()) for f, n in self.strips[:, 3:5]],
            "fold_list": fold_lists,
            "inc_list": [inc[g].tolist() for g in range(G)],
            "first_list": first.tolist(),
            "last_list": last.tolist(),
            "angles": self.angles,
            "strips": self.strips,
            "rot": self.rotations,
            "rot_key": rot_key,
            "inc_flat": inc.ravel(),
            "key": (np.arange(G)[:, None] * 4 * PAD + inc + PAD).ravel(),
            "ang_flat": self.angles.reshape(G * N, N_DOF),
            "N": N,
            "first": first,
            "last": last,
            "folds": self.folds,
            "n_folds": n_folds,
            "paired": paired,
        }


def same_folds(fa, sa, fb, sb):
    na, nb = np.sum(fa < PAD - 1), np.sum(fb < PAD - 1)
    return bool(na == nb and np.all(sa[:na] == sb[:nb]))


def evaluate(t, strip, inclination, rotation):
    """Relaxed poses (M, 23) of M queries in fine strips (``strip`` from t['strip_map'])."""
    first, count = t["strips"][strip, 3], t["strips"][strip, 4]
    rot = t["rot"]
    offset = rotation - rot[first]
    j = np.searchsorted(t["rot_key"], strip * 4 * PAD + offset, side="right") - 1 - first
    j = np.clip(j, 0, count - 2)
    g0 = first + j
    g1 = g0 + 1
    u = np.clip((rotation - rot[g0]) / (rot[g1] - rot[g0]), 0.0, 1.0)
    f0, f1 = t["folds"][g0], t["folds"][g1]
    paired = t["paired"][g0]
    f_u = (1.0 - u)[:, None] * f0 + u[:, None] * f1
    n_u = np.sum(f_u <= inclination[:, None], axis=1)
    n0 = np.where(paired, n_u, np.sum(f0 <= inclination[:, None], axis=1))
    n1 = np.where(paired, n_u, np.sum(f1 <= inclination[:, None], axis=1))
    # Fold-aligned reading near a paired fold, fading out over ALIGN_RAD.
    dist = np.abs(inclination[:, None] - f_u)
    e = np.argmin(dist, axis=1)
    rows = np.arange(len(e))
    w = np.where(paired & (t["n_folds"][g0] > 0), np.clip(1.0 - dist[rows, e] / ALIGN_RAD, 0.0, 1.0), 0.0)
    y0 = inclination + w * (f0[rows, e] - f_u[rows, e])
    y1 = inclination + w * (f1[rows, e] - f_u[rows, e])
    q0 = _column(t, g0, n0, y0)
    q1 = _column(t, g1, n1, y1)
    return q0 + u[:, None] * (q1 - q0)


def evaluate_one(t, strip, inclination, rotation):
    """:func:`evaluate` for one query, in plain Python (the same arithmetic)."""
    first, count, rots = t["strip_list"][strip]
    j = min(max(bisect.bisect_right(rots, rotation) - 1, 0), count - 2)
    g0, g1 = first + j, first + j + 1
    r0, r1 = rots[j], rots[j + 1]
    u = min(max((rotation - r0) / (r1 - r0), 0.0), 1.0)
    f0, f1 = t["fold_list"][g0], t["fold_list"][g1]
    y0 = y1 = inclination
    if t["paired"][g0]:
        f_u = [(1.0 - u) * a + u * b for a, b in zip(f0, f1)]
        n0 = n1 = sum(f <= inclination for f in f_u)
        if f_u:
            e = min(range(len(f_u)), key=lambda k: abs(inclination - f_u[k]))
            w = min(max(1.0 - abs(inclination - f_u[e]) / ALIGN_RAD, 0.0), 1.0)
            y0 = inclination + w * (f0[e] - f_u[e])
            y1 = inclination + w * (f1[e] - f_u[e])
    else:
        n0 = sum(f <= inclination for f in f0)
        n1 = sum(f <= inclination for f in f1)
    q0 = _column_one(t, g0, n0, y0)
    q1 = _column_one(t, g1, n1, y1)
    return q0 + u * (q1 - q0)


def _column_one(t, g, n, y):
    n = min(n, len(t["fold_list"][g]))
    first, last = t["first_list"][g][n], t["last_list"][g][n]
    inc = t["inc_list"][g]
    yc = min(max(y, inc[first]), inc[last])
    p = bisect.bisect_right(inc, yc, first, last + 1) - 1
    p = min(max(p, first), max(last - 1, first))
    nxt = min(p + 1, last)
    span = inc[nxt] - inc[p]
    v = (yc - inc[p]) / span if span > 0 else 0.0
    A = t["angles"][g]
    return A[p] + v * (A[nxt] - A[p])


def _column(t, g, n, y):
    """Pose of fine column g on its segment n at inclination y (clamped to the segment)."""
    N = t["N"]
    n = np.minimum(n, t["n_folds"][g])
    first = t["first"][g, n]
    last = t["last"][g, n]
    inc = t["inc_flat"]
    base = g * N
    yc = np.clip(y, inc[base + first], inc[base + last])
    p = np.searchsorted(t["key"], g * 4 * PAD + yc + PAD, side="right") - 1 - base
    p = np.clip(p, first, np.maximum(last - 1, first))
    nxt = np.minimum(p + 1, last)
    a, b = inc[base + p], inc[base + nxt]
    span = b - a
    v = np.where(span > 0, (yc - a) / np.where(span > 0, span, 1.0), 0.0)[:, None]
    A = t["ang_flat"]
    return A[base + p] + v * (A[base + nxt] - A[base + p])


__all__ = ["ALIGN_RAD", "FoldColumns", "PAD", "evaluate", "evaluate_one", "same_folds"]
