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

MuJoCo's joint springs are linear (4.0's polynomial stiffness is smooth, not
this law), and a Python passive callback triples the step's cost, so the law
is realised exactly as MuJoCo applies it: as a sum of linear springs on the
length ``L = theta + c psi``, one-sided but for the first (a plain joint
spring where no tenodesis couples the joint).  Their stiffnesses add up to a
stiffness that steps through the double exponential's own values at
``KNOTS_PER_SIDE`` + 1 evenly spaced knots per side: K0 from the rest angle,
the curve's stiffness at each knot from there on, R K0 from the range end on
(the moment is piecewise linear, its potential piecewise quadratic).  Each
one-sided spring is an actuator without control whose affine bias is the
spring's force, clamped to zero on its dead side by its force range; L is the
joint itself, or one fixed tendon per coupled joint.  Measured (callgrind, the
fast dance of benchmarks/real_characters.py): 4 % fewer instructions per step
than the same springs as 150 fixed tendons with ``springlength`` dead bands
(their Jacobians and spring-damper pass cost more than 150 actuators on the
joints and 12 tendons); either way the springs are about a third of the
step.  The statics use the very same springs (:class:`TendonSprings`:
energy, gradient, Hessian), so the relaxed pose of the lookup and of the
simulation is the same pose.
"""

from dataclasses import dataclass

import numpy as np

from ..hand.dofs import N_DOF

KNOTS_PER_SIDE = 3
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
class TendonSprings:
    """Passive springs as MuJoCo applies them (:meth:`mjcf_elements`), in blocks of one DOF each.

    Spring j of DOF i has length ``L = q_i + coupling_i q_{partner_i}``,
    stiffness ``stiffness[i, j]`` and dead band ``[lower[i, j], upper[i, j]]``:
    force ``-k (L - upper)`` above it, ``-k (L - lower)`` below it, none inside.
    """

    stiffness: np.ndarray  # (23, S) N m/rad
    lower: np.ndarray  # (23, S) rad
    upper: np.ndarray  # (23, S) rad
    partner: np.ndarray  # (23,) int: the DOF each block's springs also pull (the wrist's flexion)
    coupling: np.ndarray  # (23,) coefficient of the partner in the spring length (0 = none)

    def lengths(self, q):
        q = np.atleast_2d(q)
        return (q + self.coupling * q[:, self.partner])[:, :, None]

    def _stretch(self, q):
        """(stretch past each spring's dead band (N,23,S), which springs act (N,23,S))."""
        L = self.lengths(q)
        over, under = L - self.upper, L - self.lower
        above, below = over > 0.0, under < 0.0
        return np.where(above, over, 0.0) + np.where(below, under, 0.0), above | below

    def _torques(self, F):
        """Joint torques (N,23) from the blocks' spring forces F (N,23) along their lengths L."""
        torques = -F
        coupled = np.nonzero(self.coupling)[0]
        if len(coupled):
            np.add.at(torques.T, self.partner[coupled], -(F[:, coupled] * self.coupling[coupled]).T)
        return torques

    def block_forces(self, q):
        """(N,23): each block's force along L (its springs summed; positive = pulls L down)."""
        return np.sum(self.stiffness * self._stretch(q)[0], axis=2)

    def block_stiffness(self, q):
        """(N,23): each block's active stiffness dF/dL at q."""
        return np.sum(np.where(self._stretch(q)[1], self.stiffness, 0.0), axis=2)

    def energy(self, q):
        """Potential (N,) of the springs at poses q (N,23)."""
        stretch = self._stretch(q)[0]
        return 0.5 * np.sum(self.stiffness * stretch * stretch, axis=(1, 2))

    def torques(self, q):
        """Passive joint torques (N,23) (MuJoCo's qfrc_spring plus the passive actuators' qfrc_actuator)."""
        return self._torques(self.block_forces(q))

    def evaluate(self, q):
        """(energy (N,), torques (N,23), Hessian d2V/dq2 (N,23,23)) at poses q (N,23), in one pass."""
        q = np.atleast_2d(q)
        stretch, acting = self._stretch(q)
        k_stretch = self.stiffness * stretch
        energy = 0.5 * np.sum(k_stretch * stretch, axis=(1, 2))
        torques = self._torques(np.sum(k_stretch, axis=2))
        kappa = np.sum(np.where(acting, self.stiffness, 0.0), axis=2)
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

    def joint_springs(self):
        """(stiffness (23,), springref (23,)) of the springs MuJoCo can hold as plain joint
        springs: the first (two-sided, K0) spring of every block its partner does not pull."""
        plain = self.coupling == 0.0
        return np.where(plain, self.stiffness[:, 0], 0.0), np.where(plain, self.lower[:, 0], 0.0)

    def mjcf_elements(self, dof_names):
        """MJCF for the springs :meth:`joint_springs` leaves: (``<fixed>`` tendons, ``<general>``
        actuators).  Each spring is one actuator with no control (gain 0) and an affine bias, the
        spring's force ``-k (L - end)``; a one-sided spring's force range clamps it to zero on the
        dead band's side, which is what the dead band does.  L is the joint angle itself where no
        tenodesis couples the joint, else one fixed tendon per coupled joint (``q + c psi``) that
        all its springs pull.  Written at full precision: the statics' torques are these to
        rounding."""
        tendons, actuators = [], []
        for i, name in enumerate(dof_names):
            coupled = self.coupling[i] != 0.0
            if coupled:
                partner = dof_names[int(self.partner[i])]
                tendons.append(f'<fixed name="passive_{name}"><joint joint="{name}" coef="1"/>'
                               f'<joint joint="{partner}" coef="{float(self.coupling[i])!r}"/></fixed>')
                transmission = f'tendon="passive_{name}"'
            else:
                transmission = f'joint="{name}"'
            for j in range(self.stiffness.shape[1]):
                k = float(self.stiffness[i, j])
                if k <= 0.0 or (j == 0 and not coupled):
                    continue
                lo, hi = float(self.lower[i, j]), float(self.upper[i, j])
                if lo <= -FAR:  # pulls down above ``hi`` only
                    end, clamp = hi, ' forcelimited="true" forcerange="-1e30 0"'
                elif hi >= FAR:  # pushes up below ``lo`` only
                    end, clamp = lo, ' forcelimited="true" forcerange="0 1e30"'
                else:  # the two-sided first spring (dead band [r, r])
                    end, clamp = lo, ""
                actuators.append(f'<general name="passive_{name}_{j}" {transmission} gainprm="0" biastype="affine" '
                                 f'biasprm="{k * end!r} {-k!r} 0"{clamp}/>')
        return tendons, actuators


def knots(span):
    """Knot offsets (..., KNOTS_PER_SIDE + 1) from the rest angle toward one range end
    ``span`` away: evenly spaced, the first at the rest angle, the last at the end."""
    return np.asarray(span, dtype=float)[..., None] * (np.arange(KNOTS_PER_SIDE + 1) / KNOTS_PER_SIDE)


def _side_steps(k0, rate, other, span):
    """One side of the law: the stiffness steps past the rest angle and their offsets from it,
    both (..., KNOTS_PER_SIDE).  From each knot on, the stiffness is the double
    exponential's at that knot, K0 (exp(rate y) + exp(-other y)) / 2 (R K0 from the
    range end on), never decreasing."""
    y = knots(span)
    k = np.asarray(k0, dtype=float)[..., None] * (np.exp(rate[..., None] * y) + np.exp(-other[..., None] * y)) / 2.0
    k = np.maximum.accumulate(k, axis=-1)
    return np.diff(k, axis=-1), y[..., 1:]


def build_springs(rest, k0, ranges, end_ratios, coupling, partner):
    """The :class:`TendonSprings` of the law for every DOF.

    rest, k0, coupling: (23,); ranges, end_ratios: (23,2); partner: (23,) int.
    Each DOF's block: first a two-sided spring of stiffness K0 about its rest
    angle (dead band [r, r]), then ``KNOTS_PER_SIDE`` one-sided springs toward its
    high end (dead band ``[-FAR, r + y_j]``) and as many toward its low end
    (``[r - y_j, FAR]``), each adding the stiffness step at its knot.
    """
    r = np.asarray(rest, dtype=float)
    rng = np.asarray(ranges, dtype=float)
    a, b = exponents(r, rng, end_ratios)
    up_k, up_y = _side_steps(k0, b, a, rng[:, 1] - r)
    lo_k, lo_y = _side_steps(k0, a, b, r - rng[:, 0])
    n = up_k.shape[1]
    k0 = np.asarray(k0, dtype=float)[:, None]
    stiffness = np.concatenate([k0, up_k, lo_k], axis=1)
    lower = np.concatenate([r[:, None], np.full((N_DOF, n), -FAR), r[:, None] - lo_y], axis=1)
    upper = np.concatenate([r[:, None], r[:, None] + up_y, np.full((N_DOF, n), FAR)], axis=1)
    return TendonSprings(stiffness, lower, upper, np.asarray(partner, dtype=int),
                         np.asarray(coupling, dtype=float))


def unit_moment(x, rest, ranges, end_ratios):
    """The piecewise-linear law's moment (N m) per unit K0 at stretch x, per DOF (23,): what
    :func:`build_springs` realises, divided by K0 (it is linear in K0)."""
    springs = build_springs(rest, np.ones(N_DOF), ranges, end_ratios, np.zeros(N_DOF), np.zeros(N_DOF, dtype=int))
    q = np.asarray(rest, dtype=float) + np.asarray(x, dtype=float)
    return springs.torques(q[None])[0]
