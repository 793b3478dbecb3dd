"""Anderson acceleration of a fixed-point iteration x <- F(x).

The physiological tuning's constants (stiffness, rest angles, tenodesis
coefficients) are a fixed point of one round of calibration solves.  Plain
iteration converges linearly, halving the error each round (22 rounds on the
default hand); Anderson's method (Walker & Ni 2011, "Anderson acceleration
for fixed-point iterations", SIAM J. Numer. Anal. 49) mixes the last few
rounds' results so that the error falls far faster, for the same work per
round.  The mixing only chooses where the next round starts: every round is
a full calibration, and convergence is judged on its own change.
"""

import numpy as np

DEPTH = 3  # rounds remembered


class Anderson:
    """The next start of a fixed-point iteration from the rounds seen so far.

    ``next(x, fx)``: the round just done started at ``x`` and gave ``fx = F(x)``;
    returns where the next round starts.  ``reset()`` forgets the history (after a
    start the caller would not take).
    """

    def __init__(self, depth=DEPTH):
        self.depth = depth
        self._f = []  # F(x) of the remembered rounds
        self._g = []  # their residuals F(x) - x

    def reset(self):
        self._f, self._g = [], []

    def next(self, x, fx):
        x, fx = np.asarray(x, dtype=float), np.asarray(fx, dtype=float)
        self._f.append(fx)
        self._g.append(fx - x)
        if len(self._g) > self.depth + 1:
            self._f.pop(0)
            self._g.pop(0)
        if len(self._g) < 2:
            return fx
        dG = np.stack([b - a for a, b in zip(self._g[:-1], self._g[1:])], axis=1)
        dF = np.stack([b - a for a, b in zip(self._f[:-1], self._f[1:])], axis=1)
        gamma, *_ = np.linalg.lstsq(dG, self._g[-1], rcond=None)
        out = fx - dF @ gamma
        return out if np.all(np.isfinite(out)) else fx
