"""Tuning the physiological passive model: measured stiffness, Table 2's calibration kept.

Every joint gets the law of :mod:`..physics.passive` (soft about a rest
angle, stiffening toward both ends of its range).  Its two constants per
joint come from the data where the data have them, and from Table 2's
calibration otherwise, so that the free steady state still rests at every
observed angle of [NS06] Table 2 in its calibration orientation:

- finger MCP / PIP / DIP flexion: mid-range stiffness K0 measured [Tsa23]
  (thumb MCP and IP as the index's MCP and PIP [Bar18]); the rest angle is
  solved from the Table 2 observation.  Measured K0 is 2.6-6x the paper's
  linear stiffness, and it is what makes the fingers monostable: with the
  paper's rest angles kept and K0 fitted instead, the full hand stays
  bistable palm up (measured: two rest poses up to 84 degrees apart over 55
  of 2664 orientations at 5-degree spacing), as the planar prototype of the
  reference notes warned.
- finger MCP abduction: K0 measured [Tsa23], rest angle from Table 2.
- wrist flexion and deviation, thumb CMC abduction and flexion: rest angle
  from Table 2 (the user's), K0 fitted to the observation (the paper's rule;
  the wrist's flexion K0 agrees with Formica's measured 0.554 N m/rad).
- thumb CMC rotation: the paper's rule for untuned DOFs.

Measured stiffness belongs to an adult hand; a rig's hand of another size
gets it scaled by its own gravity torque at that joint over the reference
adult hand's (``core.default_hand``), so the relaxed angles do not depend on
the character's size, as with the paper's calibration.

End ratios R (stiffness at the range end / at the rest angle): Knutson's
MCP curve at its measured ends (computed from [Knu00], about 22 at -45
degrees and 19 at 90) for fingers and thumb.  The wrist takes
``WRIST_END_RATIO`` (no measured curve gives one): Table 2's thumb-up
observation puts the wrist's ulnar deviation 1 degree from its range end, so
with a large R the fitted mid-range stiffness collapses below the stiffness
gravity takes away when the forearm points up (the hand is then an inverted
pendulum on the wrist), and the wrist rests either radial or ulnar (measured
with the earlier staircase springs at R = 8: K0 0.24 N m/rad, -12.5 and +18.3
degrees at inclination 80, rotation 130).  With the cubic springs, which
follow the curve near the range end where the staircase fell short of it
(so the same R fitted a stiffer K0), measured on the default hand palm-up
(the steepest change of the wrist's deviation per degree of inclination, at
inclination 80, rotation 110): R = 4: K0 0.29, 8.4 degrees; R = 3: 0.34, 3.3;
R = 2.5: 0.37, 2.4; R = 2: 0.41, 1.8, what the staircase gave at R = 3.

Tenodesis [Su05]: each finger joint's spring length is ``theta + s psi``
(psi = wrist flexion, s the slope), so its rest angle moves ``s`` degrees
toward flexion per degree of wrist extension and the wrist feels the
reaction (one tendon crossing both joints: a potential, so the statics stay
a minimisation).
"""

import functools
import math

import numpy as np

from ..errors import TuningError
from ..hand import paper_data
from ..hand.dofs import DOF_INDEX, DOF_NAMES, FINGERS, N_DOF, default_rest_angles
from ..physics import passive
from ..physics.statics import equilibrium
from ..physics.tree import Tree
from .anderson import Anderson
from .calibration import (MIN_TORQUE_FRACTION, calibration_gravity, cannot_produce, max_gravity_torque,
                          untuned_stiffness)
from .tuned_hand import TENODESIS_PARTNER

WRIST_END_RATIO = 2.0
REST_TOLERANCE = 1e-10  # rad: a solved rest angle
COUPLING_PROBE = math.radians(5.0)  # the wrist's excursion either side of its sag that measures a slope
FIXED_POINT_TOLERANCE = 1e-7
REST_MARGIN = math.radians(0.5)  # a solved rest angle stays this far inside its range
MAX_ROUNDS = 100


@functools.lru_cache(maxsize=1)
def knutson_end_ratios():
    """(R_low, R_high): [Knu00]'s MCP stiffness at its measured range ends over its stiffness
    at its rest angle (wrist neutral)."""
    c = paper_data.KNUTSON2000_MCP
    th = np.linspace(*paper_data.KNUTSON2000_RANGE_DEG, 27001)
    m = (c["A1"] * np.expm1(-c["k1"] * (th - c["th1"])) - c["A2"] * np.expm1(c["k2"] * (th - c["th2"]))
         + c["A3"] * np.expm1(-c["k3"] * (th - c["phi3"])) - c["A4"] * np.expm1(c["k4"] * (th - c["phi4"])))
    k = -np.gradient(m, th)
    rest = int(np.argmin(np.abs(m)))
    return float(k[0] / k[rest]), float(k[-1] / k[rest])


def end_ratios():
    """(23, 2): R at the low and the high end of each DOF's range."""
    out = np.tile(knutson_end_ratios(), (N_DOF, 1))
    out[[DOF_INDEX["wrist_flexion"], DOF_INDEX["wrist_deviation"]]] = WRIST_END_RATIO
    return out


def tenodesis_slopes(enabled):
    """(23,): each finger flexion's [Su05] slope (0 elsewhere, or everywhere when disabled)."""
    out = np.zeros(N_DOF)
    if enabled:
        for f in FINGERS:
            for joint, slope in paper_data.SU2005_TENODESIS_SLOPES.items():
                out[DOF_INDEX[f"{f}_{joint}_flexion"]] = slope
    return out


def measured_stiffness():
    """{DOF: (K0 N m/rad of the reference adult hand, source)} where the data give one."""
    out = {}
    for f, (mcp, pip, dip, abd) in paper_data.TSAKONAS2023_STIFFNESS.items():
        for joint, k in (("mcp_flexion", mcp), ("pip_flexion", pip), ("dip_flexion", dip), ("mcp_abduction", abd)):
            out[f"{f}_{joint}"] = (k, f"[Tsa23] {f} {joint.replace('_', ' ')}")
    for dof, like in paper_data.BARRY2018_THUMB_AS_INDEX.items():
        out[dof] = (out[like][0], f"[Bar18] as {like.replace('_', ' ')}, {out[like][1]}")
    return out


@functools.lru_cache(maxsize=2)
def _reference_torque(side):
    """Largest gravity torque at each joint of the reference adult hand at the default rest pose."""
    from ..hand.geometry import default_hand

    qd = np.asarray(default_rest_angles())
    return max_gravity_torque(Tree.from_layout(default_hand(side=side)), qd)[0]


def size_scale(tree, side):
    """(23,): this hand's gravity torque at each joint over the reference adult hand's."""
    return max_gravity_torque(tree, np.asarray(default_rest_angles()))[0] / _reference_torque(side)


def _own_moment(k0, rest, x, ranges, ratios):
    """The block moment (23,) of each DOF's own springs at stretch x from rest angles ``rest``."""
    return k0 * passive.unit_moment(x, rest, ranges, ratios)


def physiological_law(tree, qd, dev, observed, members, ranges, tenodesis, side, limit_mode, limit_ratio):
    """The law's constants: (rest angles, K0, end ratios, tenodesis slopes, per-DOF sources,
    fixed-point iterations), with every observed angle reproduced in its calibration orientation."""
    ratios = end_ratios()
    slopes = tenodesis_slopes(tenodesis)
    partner = np.full(N_DOF, TENODESIS_PARTNER)
    tuned = np.array([d is not None for d in dev])
    measured = measured_stiffness()
    scale = size_scale(tree, side)
    has_k = np.array([n in measured for n in DOF_NAMES])
    k_meas = np.array([measured[n][0] * scale[i] if n in measured else np.nan for i, n in enumerate(DOF_NAMES)])
    fit_k = tuned & ~has_k  # rest angle given, stiffness fitted (the paper's rule)
    fit_r = tuned & has_k  # stiffness measured, rest angle solved
    r = qd.copy()
    tau_max0 = max_gravity_torque(tree, qd)[0]
    k0 = np.where(fit_k, tau_max0 / np.maximum(np.abs(observed - qd), 1e-3), 1.0)
    k0 = untuned_stiffness(tree, qd, k0, tuned)
    k0 = np.where(has_k, k_meas, k0)
    orientations = {key: calibration_gravity(key, side) for key in members}
    coupling = slopes.copy()
    # Each orientation's held pose, warm-starting the next round's solve there.
    last = {key: np.where(members[key], observed, r) for key in members}

    def calibrate(k0, r, coupling):
        """One round: the constants that hold every observation with these springs."""
        springs = passive.build_springs(r, k0, ranges, ratios, coupling, partner)
        new_k, new_r = k0.copy(), r.copy()
        for key, G in orientations.items():
            fixed = members[key]
            if not fixed.any():
                continue
            q, _, _ = equilibrium(tree, G, r, k0, ranges, limit_mode, k0 * limit_ratio,
                                  q0=np.where(fixed, observed, last[key]), fixed=fixed, springs=springs)
            last[key] = q[0]
            tau_g = tree.gravity_torques(q, G)[0]
            # What each tuned DOF's own springs must hold: gravity and the tenodesis
            # springs' pull on it (the wrist) together.
            need = -(tau_g + springs.torques(q)[0] + springs.block_forces(q)[0])
            psi = q[0, TENODESIS_PARTNER]
            x = np.where(fixed, observed + coupling * psi - r, 0.0)
            tau_cap = max_gravity_torque(tree, q)[0]
            stiff = np.nonzero(fixed & fit_k)[0]
            if len(stiff):
                u = passive.unit_moment(x, r, ranges, ratios)
                for i in stiff:
                    travel = observed[i] - qd[i]
                    if need[i] * u[i] <= 0 or abs(tau_g[i]) < MIN_TORQUE_FRACTION * tau_cap[i]:
                        raise TuningError(cannot_produce(DOF_NAMES[i], travel, key, tau_g[i], tau_cap[i]))
                    new_k[i] = need[i] / u[i]
            solve = fixed & fit_r
            if solve.any():
                new_r[solve] = _solve_rest(k0, r, observed, coupling * psi, need, solve, ranges, ratios, key, tau_g)
        new_k = np.where(has_k, k_meas, untuned_stiffness(tree, qd, new_k, tuned))
        new_c = coupling
        if tenodesis:
            new_c = _fit_coupling(tree, springs, r, k0, coupling, slopes, observed, ranges, limit_mode, side)
        return new_k, new_r, new_c

    # Rounds start where Anderson's mixing of the last ones points (stiffness by its
    # logarithm, so it stays positive); a round that fails from a mixed start is taken
    # again from the last round's own result, unmixed.
    r_lo, r_hi = np.asarray(ranges, dtype=float).T + np.array([[REST_MARGIN], [-REST_MARGIN]])
    mixer = Anderson()
    state, plain = (k0, r, coupling), None
    iterations = 0
    for iterations in range(1, MAX_ROUNDS + 1):
        try:
            new = calibrate(*state)
        except TuningError:
            if plain is None or state is plain:
                raise
            mixer.reset()
            state = plain
            new = calibrate(*state)
        k0, r, coupling = state
        new_k, new_r, new_c = new
        change = max(float(np.max(np.abs(new_k - k0) / k0)), float(np.max(np.abs(new_r - r))),
                     float(np.max(np.abs(new_c - coupling))))
        plain = new
        if change < FIXED_POINT_TOLERANCE:
            k0, r, coupling = new
            break
        v = mixer.next(np.concatenate([np.log(k0), r, coupling]), np.concatenate([np.log(new_k), new_r, new_c]))
        state = (np.exp(v[:N_DOF]), np.where(fit_r, np.clip(v[N_DOF:2 * N_DOF], r_lo, r_hi), new_r),
                 v[2 * N_DOF:])
    else:
        raise TuningError("The passive model's tuning did not converge; check the set points and deviations.")
    if not np.all(np.isfinite(k0)) or np.any(k0 <= 0) or not np.all(np.isfinite(r)):
        raise TuningError("The tuning produced a non-positive stiffness; check the set points and deviations.")
    sources = _sources(measured, scale, fit_k, fit_r, has_k, tuned, dev)
    return r, k0, ratios, coupling, slopes, sources, iterations


def _fit_coupling(tree, springs, r, k0, coupling, slopes, observed, ranges, limit_mode, side):
    """Tendon coefficients that make the relaxed fingers follow [Su05]'s slopes palm down.

    Palm down (the wrist held at its calibrated sag, as the acceptance check has it; Su's
    posture is not in the abstract) gravity's pull on the horizontal finger stiffens it,
    so a rest angle shifted by ``c psi`` moves the finger only part of the way (57-70 %
    at the ring and little MCP): each coefficient is ``slope / gain``, the gain measured
    against the same springs without the coupling."""
    G = calibration_gravity("palm_down", side)
    held = np.zeros(N_DOF, dtype=bool)
    held[TENODESIS_PARTNER] = True
    psi0 = observed[TENODESIS_PARTNER]
    start = r.copy()
    start[TENODESIS_PARTNER] = psi0
    plain = springs.uncoupled()
    q_c = equilibrium(tree, G, r, k0, ranges, limit_mode, None, q0=start, fixed=held, springs=springs)[0][0]
    q_0 = equilibrium(tree, G, r, k0, ranges, limit_mode, None, q0=start, fixed=held, springs=plain)[0][0]
    coupled = coupling != 0.0
    out = coupling.copy()
    gain = (q_c - q_0)[coupled] / (-coupling[coupled] * psi0)
    # Half steps: the gain itself changes with the shift where it crosses a knot of the
    # law (the little finger's DIP: the plain update there flips back and forth).
    out[coupled] = 0.5 * (coupling[coupled] + slopes[coupled] / np.clip(gain, 0.2, 5.0))
    return out


def _solve_rest(k0, r, observed, shift, need, solve, ranges, ratios, key, tau_g):
    """Rest angles of the DOFs in ``solve`` at which their own springs hold ``need`` at the
    observed angle (the moment grows with the rest angle)."""
    rng = np.asarray(ranges, dtype=float)
    lo = np.where(solve, rng[:, 0] + REST_MARGIN, r)
    hi = np.where(solve, rng[:, 1] - REST_MARGIN, r)

    def moment(rest):
        rr = np.where(solve, rest, r)
        return _own_moment(k0, rr, np.where(solve, observed + shift - rr, 0.0), ranges, ratios)

    m_lo, m_hi = moment(lo), moment(hi)
    bad = solve & ~((m_lo <= need) & (need <= m_hi))
    if bad.any():
        i = int(np.nonzero(bad)[0][0])
        raise TuningError(
            f"The observed angle of {DOF_NAMES[i]} ({math.degrees(observed[i]):.1f} deg) in the "
            f"'{key.replace('_', ' ')}' calibration orientation cannot be reached with its measured passive "
            f"stiffness ({k0[i]:.3g} N m/rad) under gravity's {tau_g[i]:+.2g} N m: no rest angle inside its range "
            "holds it there; check its deviation, or use the paper's passive model."
        )
    # Illinois regula falsi on each bracket, all DOFs at once (a dozen evaluations).
    f_lo, f_hi = m_lo - need, m_hi - need
    x = lo
    side = np.zeros(N_DOF)
    for _ in range(60):
        x_before = x
        denom = np.where(solve & (f_hi != f_lo), f_hi - f_lo, 1.0)
        x = np.where(solve, np.clip(hi - f_hi * (hi - lo) / denom, lo, hi), r)
        f = moment(x) - need
        up = f < 0  # the root lies above x
        lo, f_lo, f_hi = np.where(up, x, lo), np.where(up, f, f_lo), np.where(up & (side == 1), 0.5 * f_hi, f_hi)
        hi, f_hi, f_lo = np.where(~up, x, hi), np.where(~up, f, f_hi), np.where(~up & (side == -1), 0.5 * f_lo, f_lo)
        side = np.where(up, 1, -1)
        if np.max(np.where(solve, np.abs(x - x_before), 0.0)) < REST_TOLERANCE:
            break
    return x[solve]


def _sources(measured, scale, fit_k, fit_r, has_k, tuned, dev):
    out = {}
    for i, n in enumerate(DOF_NAMES):
        if has_k[i]:
            k = f"measured: {measured[n][1]}, scaled x{scale[i]:.3f} to this hand's size"
        elif fit_k[i]:
            k = "fitted to the Table 2 observation ([NS06] eq. 4 with this law)"
        else:
            k = "untuned rule: at most 2 degrees of gravity deflection, not below the flexion beside it"
        if fit_r[i]:
            rest = "solved from the Table 2 observation (set point + deviation)"
        else:
            rest = "the set point (Table 2 'Angle' by default)"
        out[n] = {"stiffness_source": k, "rest_source": rest}
    return out
