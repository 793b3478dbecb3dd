"""Natural cubic spline (C2) through keyed samples, with derivatives.

The dynamic simulation needs the forearm's acceleration between animation
frames; a C2 spline gives a continuous one, so the hand does not feel a kick
at every frame and the result does not depend on the frame rate.
"""

import numpy as np


class CubicSpline:
    """Natural cubic spline through (t_i, y_i); ``y`` is (n,) or (n, k)."""

    def __init__(self, t, y):
        t = np.asarray(t, dtype=float)
        y = np.asarray(y, dtype=float)
        self.squeeze = y.ndim == 1
        y = y.reshape(len(t), -1)
        n = len(t)
        self.t, self.y = t, y
        h = np.diff(t)
        M = np.zeros_like(y)  # second derivatives at the knots
        if n > 2:
            # Tridiagonal system for interior second derivatives (Thomas algorithm).
            a = h[:-1].copy()
            b = 2.0 * (h[:-1] + h[1:])
            c = h[1:].copy()
            r = 6.0 * ((y[2:] - y[1:-1]) / h[1:, None] - (y[1:-1] - y[:-2]) / h[:-1, None])
            m = n - 2
            cp = np.empty(m)
            rp = np.empty_like(r)
            cp[0] = c[0] / b[0]
            rp[0] = r[0] / b[0]
            for i in range(1, m):
                den = b[i] - a[i] * cp[i - 1]
                cp[i] = c[i] / den
                rp[i] = (r[i] - a[i] * rp[i - 1]) / den
            sol = np.empty_like(r)
            sol[-1] = rp[-1]
            for i in range(m - 2, -1, -1):
                sol[i] = rp[i] - cp[i] * sol[i + 1]
            M[1:-1] = sol
        self.M = M
        self.h = h

    def __call__(self, x, derivative=0):
        x = np.asarray(x, dtype=float)
        t, y, M, h = self.t, self.y, self.M, self.h
        i = np.clip(np.searchsorted(t, x, side="right") - 1, 0, len(t) - 2)
        hi = h[i][:, None] if x.ndim else h[i]
        A = (t[i + 1] - x)[..., None] if x.ndim else t[i + 1] - x
        B = (x - t[i])[..., None] if x.ndim else x - t[i]
        y0, y1, M0, M1 = y[i], y[i + 1], M[i], M[i + 1]
        if derivative == 0:
            out = (M0 * A**3 + M1 * B**3) / (6 * hi) + (y0 / hi - M0 * hi / 6) * A + (y1 / hi - M1 * hi / 6) * B
        elif derivative == 1:
            out = (-M0 * A**2 + M1 * B**2) / (2 * hi) - (y0 / hi - M0 * hi / 6) + (y1 / hi - M1 * hi / 6)
        elif derivative == 2:
            out = (M0 * A + M1 * B) / hi
        else:
            raise ValueError("derivative must be 0, 1 or 2")
        return out[..., 0] if self.squeeze else out
