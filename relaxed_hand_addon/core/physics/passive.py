"""Physiological passive joints: soft about the rest angle, stiffening toward both range ends.

The law (reference: shared biomechanics notes, after Knutson et al. 2000's
double exponential; constants in :mod:`..hand.paper_data`), with
``x = theta + c * psi - r`` the joint's stretch from its rest angle ``r``
(``psi`` the wrist flexion, ``c`` the tenodesis slope, 0 for joints it does
not couple)::

    M(x) = K0 ((exp(-a x) - 1) / (2 a) - (exp(b x) - 1) / (2 b))
    a = ln(2 R_lo) / (r - lo),  b = ln(2 R_hi) / (hi - r)

so M(0) = 0, the stiffness -dM/dx is K0 at the rest angle and R_lo K0 /
R_hi K0 at the range ends.  ``c * psi`` is the tenodesis: the rest angle
moves by ``-c`` per unit of wrist flexion, and the wrist feels ``c M`` back
(the coupling is one tendon crossing both joints, so it has a potential and
the hand stays conservative).

MuJoCo applies it as it stands, with no per-step Python callback (which
triples a step's cost): a few springs on the length ``L = theta + c psi``,
each a polynomial ``F = k1 x + k2 x^2 + k3 x^3`` of its stretch past a dead
band, which is what MuJoCo 4's joint and tendon springs are (``stiffness``
with three coefficients, ``springlength`` with two values).  Per DOF
(:data:`LAWS`, "cubic", the default since the springs moved into tendons):

- a linear spring K0 about the rest angle, both ways (the joint's own spring
  where no tenodesis couples the joint, else a tendon ``theta + c psi``);
- per side one cubic spring from :data:`CUBIC_START` of the way to the range
  end on, its stiffness ``K0 (p t + q t^2)`` (t its stretch over the span),
  fitted to the double exponential's stiffness halfway from there and at the
  range end (so R-fold there exactly), ``p, q >= 0``: the stiffness never
  falls, and is continuous everywhere.

Measured against the double exponential over each side of every range of the
default hand (moment error over the moment at the range end): 2.8 % rms at the
median side, 4.1 % at the worst, 6.7 % at most anywhere.  The earlier
realisation ("staircase", which records stored before it keep): K0, then
three one-sided linear springs per side adding the curve's stiffness at
evenly spaced knots: 14 % rms at the median side, 48 % at most, and 150
passive elements (clamped actuators) instead of 58 (callgrind, a step of the
driven hand at rest: 158 k instructions with the staircase, 127 k with the
cubic tendons, 100 k with the paper's linear joint springs; ``make bench``
times them side by side).  The statics
use the very same springs (:class:`PassiveSprings`: energy, gradient,
Hessian), so the relaxed pose of the lookup and of the simulation is the
same pose.
"""

from dataclasses import dataclass, replace

import numpy as np

from ..hand.dofs import N_DOF

LAWS = ("cubic", "staircase")
DEFAULT_LAW = "cubic"  # what a tuning makes; "staircase" is kept for hands stored before it
CUBIC_START = 0.3  # of the span from the rest angle to the range end, where a side's cubic spring starts
KNOTS_PER_SIDE = 3  # the staircase's knots per side
# A one-sided spring's far dead-band end: beyond any joint's reach (radians).
FAR = 100.0


def double_exponential(x, k0, a, b):
    """The exact law: passive moment M(x) (N m) at stretch x (rad) from the rest angle."""
    return k0 * ((np.exp(-a * x) - 1.0) / (2.0 * a) - (np.exp(b * x) - 1.0) / (2.0 * b))


def exponents(rest, ranges, end_ratios):
    """(a, b) per DOF: the stiffening rates toward the low and the high end of the range."""
    rng = np.asarray(ranges, dtype=float)
    ratios = np.asarray(end_ratios, dtype=float)
    r = np.asarray(rest, dtype=float)
    return np.log(2.0 * ratios[:, 0]) / (r - rng[:, 0]), np.log(2.0 * ratios[:, 1]) / (rng[:, 1] - r)


@dataclass(frozen=True)
class PassiveSprings:
    """Passive springs as MuJoCo applies them (:meth:`mjcf_tendons`), in blocks of one DOF each.

    Spring j of DOF i has length ``L = q_i + coupling_i q_{partner_i}``, dead band
    ``[lower[i, j], upper[i, j]]`` and polynomial ``coefficients[i, j] = (k1, k2, k3)``:
    with ``x`` the stretch past the dead band (``L - upper`` above it, ``L - lower``
    below it, 0 inside), its force along L is ``-(k1 x + k2 x^2 + k3 x^3)``
    (MuJoCo's tendon spring).
    """

    coefficients: np.ndarray  # (23, S, 3): k1 N m/rad, k2 N m/rad^2, k3 N m/rad^3
    lower: np.ndarray  # (23, S) rad
    upper: np.ndarray  # (23, S) rad
    partner: np.ndarray  # (23,) int: the DOF each block's springs also pull (the wrist's flexion)
    coupling: np.ndarray  # (23,) coefficient of the partner in the spring length (0 = none)

    def lengths(self, q):
        q = np.atleast_2d(q)
        return (q + self.coupling * q[:, self.partner])[:, :, None]

    def _stretch(self, q):
        """(stretch past each spring's dead band (N,23,S), which springs act (N,23,S)).  A
        spring acts on its dead band's ends too: a two-sided spring at its rest length has its
        linear stiffness, a one-sided one none (it has no linear term)."""
        L = self.lengths(q)
        over, under = L - self.upper, L - self.lower
        return np.where(over > 0.0, over, 0.0) + np.where(under < 0.0, under, 0.0), (over >= 0.0) | (under <= 0.0)

    def _torques(self, F):
        """Joint torques (N,23) from the blocks' spring forces F (N,23) along their lengths L."""
        torques = -F
        coupled = np.nonzero(self.coupling)[0]
        if len(coupled):
            np.add.at(torques.T, self.partner[coupled], -(F[:, coupled] * self.coupling[coupled]).T)
        return torques

    def _terms(self, q):
        """(energy (N,23,S), force (N,23,S), stiffness (N,23,S)) of every spring at poses q."""
        x, acting = self._stretch(q)
        k1, k2, k3 = self.coefficients[..., 0], self.coefficients[..., 1], self.coefficients[..., 2]
        x2 = x * x
        energy = x2 * (0.5 * k1 + x * (k2 / 3.0 + 0.25 * k3 * x))
        force = x * (k1 + x * (k2 + k3 * x))
        stiffness = np.where(acting, k1, 0.0) + x * (2.0 * k2 + 3.0 * k3 * x)
        return energy, force, stiffness

    def block_forces(self, q):
        """(N,23): each block's force along L (its springs summed; positive = pulls L down)."""
        return np.sum(self._terms(q)[1], axis=2)

    def block_stiffness(self, q):
        """(N,23): each block's stiffness dF/dL at q."""
        return np.sum(self._terms(q)[2], axis=2)

    def energy(self, q):
        """Potential (N,) of the springs at poses q (N,23)."""
        return np.sum(self._terms(q)[0], axis=(1, 2))

    def torques(self, q):
        """Passive joint torques (N,23) (MuJoCo's qfrc_spring)."""
        return self._torques(self.block_forces(q))

    def evaluate(self, q):
        """(energy (N,), torques (N,23), Hessian d2V/dq2 (N,23,23)) at poses q (N,23), in one pass."""
        q = np.atleast_2d(q)
        e, f, k = self._terms(q)
        energy = np.sum(e, axis=(1, 2))
        torques = self._torques(np.sum(f, axis=2))
        kappa = np.sum(k, axis=2)
        H = np.zeros((len(q), N_DOF, N_DOF))
        diag = np.arange(N_DOF)
        H[:, diag, diag] = kappa
        coupled = np.nonzero(self.coupling)[0]
        if len(coupled):
            p, c = self.partner[coupled], self.coupling[coupled]
            cross = kappa[:, coupled] * c
            H[:, coupled, p] += cross
            H[:, p, coupled] += cross
            np.add.at(H, (slice(None), p, p), cross * c)
        return energy, torques, H

    def uncoupled(self):
        """The same springs with no tenodesis (each length the joint alone)."""
        return replace(self, coupling=np.zeros(N_DOF))

    def joint_springs(self):
        """(stiffness (23,), springref (23,)) of the springs MuJoCo can hold as plain joint
        springs: the first (two-sided, linear) spring of every block its partner does not pull."""
        plain = self.coupling == 0.0
        return np.where(plain, self.coefficients[:, 0, 0], 0.0), np.where(plain, self.lower[:, 0], 0.0)

    def mjcf_tendons(self, dof_names):
        """``<fixed>`` tendons of the springs :meth:`joint_springs` leaves, each a MuJoCo tendon
        spring: its dead band as ``springlength``, its polynomial as ``stiffness`` (on the joint
        alone, or on the joint and the wrist's flexion where tenodesis couples them).  Written at
        full precision: the statics' torques are these to rounding."""
        tendons = []
        for i, name in enumerate(dof_names):
            coupled = self.coupling[i] != 0.0
            joints = f'<joint joint="{name}" coef="1"/>'
            if coupled:
                joints += f'<joint joint="{dof_names[int(self.partner[i])]}" coef="{float(self.coupling[i])!r}"/>'
            for j in range(self.coefficients.shape[1]):
                k = [float(v) for v in self.coefficients[i, j]]
                if not any(k) or (j == 0 and not coupled):
                    continue
                lo, hi = float(self.lower[i, j]), float(self.upper[i, j])
                tendons.append(f'<fixed name="passive_{name}_{j}" springlength="{lo!r} {hi!r}" '
                               f'stiffness="{k[0]!r} {k[1]!r} {k[2]!r}">{joints}</fixed>')
        return tendons


def _side_target(rate, other, span, law_point):
    """The double exponential's stiffness per K0 at ``law_point`` of the span (never below
    any nearer point's: the law's stiffness is taken as never falling toward the end)."""
    y = np.asarray(span, dtype=float)[..., None] * np.asarray(law_point, dtype=float)
    k = (np.exp(rate[..., None] * y) + np.exp(-other[..., None] * y)) / 2.0
    return np.maximum(np.maximum.accumulate(k, axis=-1), 1.0)


def _cubic_side(rate, other, span):
    """One side's cubic spring per K0: (p, q) of its stiffness ``p t + q t^2`` (t = stretch /
    span past its start), through the law's stiffness halfway to the end and at the end."""
    t_mid, t_end = 0.5 * (1.0 - CUBIC_START), 1.0 - CUBIC_START
    k = _side_target(rate, other, span, [CUBIC_START + t_mid, 1.0])
    d_mid, d_end = k[:, 0] - 1.0, k[:, 1] - 1.0
    det = t_mid * t_end * (t_end - t_mid)
    p = (d_mid * t_end**2 - d_end * t_mid**2) / det
    q = (d_end * t_mid - d_mid * t_end) / det
    # Where the fit would let the stiffness fall (p < 0 dips after the start; q < 0 falls
    # past the end), the nearest rising spring through the end point.
    dip = p < 0.0
    p, q = np.where(dip, 0.0, p), np.where(dip, d_end / t_end**2, q)
    fall = q < 0.0
    return np.where(fall, d_end / t_end, p), np.where(fall, 0.0, q)


def build_springs(rest, k0, ranges, end_ratios, coupling, partner, law=DEFAULT_LAW):
    """The :class:`PassiveSprings` of the law for every DOF.

    rest, k0, coupling: (23,); ranges, end_ratios: (23,2); partner: (23,) int; law: one of
    :data:`LAWS` (see the module doc).  Each DOF's block starts with a two-sided linear spring
    of stiffness K0 about its rest angle (dead band [r, r]); then, "cubic": one cubic spring
    per side from :data:`CUBIC_START` of the span on; "staircase": ``KNOTS_PER_SIDE`` one-sided
    linear springs per side, each adding the law's stiffness step at its knot.
    """
    if law not in LAWS:
        raise ValueError(f"law must be one of {LAWS}, not {law!r}")
    r = np.asarray(rest, dtype=float)
    rng = np.asarray(ranges, dtype=float)
    k0 = np.asarray(k0, dtype=float)
    a, b = exponents(r, rng, end_ratios)
    span_hi, span_lo = rng[:, 1] - r, r - rng[:, 0]
    first = np.zeros((N_DOF, 1, 3))
    first[:, 0, 0] = k0
    if law == "cubic":
        p_hi, q_hi = _cubic_side(b, a, span_hi)
        p_lo, q_lo = _cubic_side(a, b, span_lo)
        # Stiffness K0 (p t + q t^2) with t = x / span: k2 = K0 p / (2 span), k3 = K0 q / (3 span^2);
        # below the range the stretch x is negative, so k2 changes sign.
        hi = np.stack([np.zeros(N_DOF), k0 * p_hi / (2.0 * span_hi), k0 * q_hi / (3.0 * span_hi**2)], axis=1)
        lo = np.stack([np.zeros(N_DOF), -k0 * p_lo / (2.0 * span_lo), k0 * q_lo / (3.0 * span_lo**2)], axis=1)
        coefficients = np.concatenate([first, hi[:, None], lo[:, None]], axis=1)
        lower = np.stack([r, np.full(N_DOF, -FAR), r - CUBIC_START * span_lo], axis=1)
        upper = np.stack([r, r + CUBIC_START * span_hi, np.full(N_DOF, FAR)], axis=1)
    else:
        knots = np.arange(KNOTS_PER_SIDE + 1) / KNOTS_PER_SIDE
        up_k = k0[:, None] * np.diff(_side_target(b, a, span_hi, knots), axis=-1)
        lo_k = k0[:, None] * np.diff(_side_target(a, b, span_lo, knots), axis=-1)
        steps = np.zeros((N_DOF, 2 * KNOTS_PER_SIDE, 3))
        steps[:, :, 0] = np.concatenate([up_k, lo_k], axis=1)
        coefficients = np.concatenate([first, steps], axis=1)
        far = np.full((N_DOF, KNOTS_PER_SIDE), FAR)
        lower = np.concatenate([r[:, None], -far, r[:, None] - span_lo[:, None] * knots[1:]], axis=1)
        upper = np.concatenate([r[:, None], r[:, None] + span_hi[:, None] * knots[1:], far], axis=1)
    return PassiveSprings(coefficients, lower, upper, np.asarray(partner, dtype=int),
                          np.asarray(coupling, dtype=float))


def unit_moment(x, rest, ranges, end_ratios, law=DEFAULT_LAW):
    """The realised law's moment (N m) per unit K0 at stretch x, per DOF (23,): what
    :func:`build_springs` realises, divided by K0 (it is linear in K0)."""
    x = np.asarray(x, dtype=float)
    if law == "cubic":
        # The springs of build_springs in closed form: the tuning's root finds evaluate it
        # hundreds of times, and building the springs each time was a third of a tuning.
        r = np.asarray(rest, dtype=float)
        rng = np.asarray(ranges, dtype=float)
        a, b = exponents(r, rng, end_ratios)
        span_hi, span_lo = rng[:, 1] - r, r - rng[:, 0]
        p_hi, q_hi = _cubic_side(b, a, span_hi)
        p_lo, q_lo = _cubic_side(a, b, span_lo)
        y_hi = np.maximum(x - CUBIC_START * span_hi, 0.0) / span_hi
        y_lo = np.maximum(-x - CUBIC_START * span_lo, 0.0) / span_lo
        # stiffness p t + q t^2 in t = stretch / span integrates to span (p t^2 / 2 + q t^3 / 3)
        return -(x + span_hi * y_hi**2 * (p_hi / 2.0 + q_hi * y_hi / 3.0)
                 - span_lo * y_lo**2 * (p_lo / 2.0 + q_lo * y_lo / 3.0))
    springs = build_springs(rest, np.ones(N_DOF), ranges, end_ratios, np.zeros(N_DOF), np.zeros(N_DOF, dtype=int),
                            law=law)
    q = np.asarray(rest, dtype=float) + x
    return springs.torques(q[None])[0]
