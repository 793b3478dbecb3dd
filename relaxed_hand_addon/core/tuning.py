"""The paper's tuning (section 3.1): set points, stiffness from statics, damping from timing.

Stiffness (eq. 4): at the observed pose of a DOF's calibration orientation the
spring balances gravity, ``ks (theta_obs - theta_d) = tau_g``.  tau_g depends
on the DOFs tuned in other orientations (the wrist angle when the hand hangs,
say), so the whole set is solved as a fixed point: hold each orientation's
tuned DOFs at their observed angles, let the others settle with the current
stiffness, read tau_g, update ks, repeat.  At convergence the *free* steady
state of each orientation reproduces every observed angle tuned there.

Damping: ``kd = f * ks`` with one factor f per wrist DOF and one for thumb and
fingers, each fitted so that the simulated release reaches the relaxed pose in
the time of [NS06] Table 1.  "Time to relaxed pose" here is the 5 % settling
time: from release until the motion stays within 5 % of its travel of the
final relaxed angle (for the fingers: of the norm of the 12 finger flexion
angles' distance to their relaxed angles).

Untuned DOFs (MCP abduction, thumb CMC rotation; not tuned in [NS06]) get the
stiffness that keeps their largest possible gravity deflection at the rest
pose to ``UNTUNED_MAX_DEFLECTION``, and never less than the stiffness of the
flexion DOF beside them (the finger's MCP flexion, the thumb's CMC flexion).
"""

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from .blas_threads import one_blas_thread
from .hand import mjcf, paper_data
from .hand.dofs import DAMPING_GROUPS, DOF_INDEX, DOF_NAMES, FINGERS, N_DOF, calibration_of, damping_group, dof_group
from .hand.dofs import default_deviations, default_rest_angles, joint_ranges
from .errors import TuningError
from .hand.geometry import HandGeometry, validate
from .forearm import gravity_vector
from .physics.statics import equilibrium
from .physics.tree import Tree

UNTUNED_MAX_DEFLECTION = math.radians(2.0)
SETTLE_BAND = 0.05
MIN_DEVIATION = math.radians(0.1)
# Gravity torque below this fraction of the largest it could be at that joint
# counts as "gravity cannot produce this deviation".
MIN_TORQUE_FRACTION = 0.02
DEFAULT_LIMIT_STIFFNESS_RATIO = 100.0  # paper: k_lim "many times higher" than ks
FINGER_FLEXIONS = tuple(f"{f}_{j}_flexion" for f in FINGERS for j in ("mcp", "pip", "dip"))
LOOSE_FIST_FRACTION = 0.5  # loose fist: each finger flexion halfway from rest to its flexion limit


@dataclass(frozen=True)
class TunedHand:
    """A tuned hand: geometry and the three PD parameters of every DOF (radians, SI).

    ``report`` is a JSON-serialisable record of the tuning (residuals, times).
    """

    geometry: HandGeometry
    set_points: tuple
    stiffness: tuple
    damping: tuple
    damping_factors: dict
    ranges: tuple
    limit_mode: str = "mujoco"
    limit_stiffness_ratio: float = DEFAULT_LIMIT_STIFFNESS_RATIO
    deviations: tuple = ()
    report: dict = field(default_factory=dict)

    @property
    def side(self):
        return self.geometry.side

    @property
    def limit_stiffness(self):
        """Per-DOF k_lim of the paper's penalty limits (eq. 2)."""
        return np.asarray(self.stiffness) * self.limit_stiffness_ratio

    def mjcf(self, forearm="fixed"):
        """MJCF text of this hand (``forearm`` 'fixed' or 'free')."""
        return mjcf.build_mjcf(
            self.geometry, self.set_points, self.stiffness, self.damping, self.limit_mode, forearm, self.ranges
        )

    @property
    def tree(self):
        """Batched statics tree (cached on the instance)."""
        t = self.__dict__.get("_tree")
        if t is None:
            t = Tree.from_model(mjcf.compile_model(self.mjcf("fixed")))
            object.__setattr__(self, "_tree", t)
        return t

    def to_dict(self):
        """Plain JSON-serialisable dict (the model file stores this)."""
        return {
            "geometry": self.geometry.to_dict(),
            "set_points": list(map(float, self.set_points)),
            "stiffness": list(map(float, self.stiffness)),
            "damping": list(map(float, self.damping)),
            "damping_factors": {k: float(v) for k, v in self.damping_factors.items()},
            "ranges": [list(map(float, r)) for r in self.ranges],
            "limit_mode": self.limit_mode,
            "limit_stiffness_ratio": float(self.limit_stiffness_ratio),
            "deviations": [None if d is None else float(d) for d in self.deviations],
            "report": self.report,
        }

    @staticmethod
    def from_dict(d):
        """Inverse of :meth:`to_dict`, with checks."""
        try:
            hand = TunedHand(
                geometry=HandGeometry.from_dict(d["geometry"]),
                set_points=tuple(float(x) for x in d["set_points"]),
                stiffness=tuple(float(x) for x in d["stiffness"]),
                damping=tuple(float(x) for x in d["damping"]),
                damping_factors={str(k): float(v) for k, v in d["damping_factors"].items()},
                ranges=tuple((float(a), float(b)) for a, b in d["ranges"]),
                limit_mode=str(d["limit_mode"]),
                limit_stiffness_ratio=float(d["limit_stiffness_ratio"]),
                deviations=tuple(None if x is None else float(x) for x in d.get("deviations", [])),
                report=dict(d.get("report", {})),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise TuningError(f"The tuned hand record is incomplete or malformed ({exc}).") from None
        for name in ("set_points", "stiffness", "damping", "ranges"):
            arr = np.asarray(getattr(hand, name), dtype=float)
            if arr.shape[0] != N_DOF or not np.all(np.isfinite(arr)):
                raise TuningError(f"The tuned hand's {name.replace('_', ' ')} are not {N_DOF} finite values.")
        if np.any(np.asarray(hand.stiffness) <= 0) or np.any(np.asarray(hand.damping) < 0):
            raise TuningError("The tuned hand has a non-positive stiffness or a negative damping.")
        if hand.limit_mode not in mjcf.LIMIT_MODES:
            raise TuningError(f"The tuned hand's limit mode {hand.limit_mode!r} is unknown.")
        return hand


def _as_vector(values, default, what):
    """A 23-vector from None (defaults), a sequence, or a {dof name: value} dict."""
    out = list(default)
    if values is None:
        return out
    if isinstance(values, dict):
        for k, v in values.items():
            if k not in DOF_INDEX:
                raise TuningError(f"Unknown DOF {k!r} in the {what}.")
            out[DOF_INDEX[k]] = v
        return out
    values = list(values)
    if len(values) != N_DOF:
        raise TuningError(f"The {what} need {N_DOF} values, got {len(values)}.")
    return values


def calibration_gravity(key, side):
    """Gravity (m/s^2, forearm frame) of a calibration orientation for this side."""
    inc, rot = (math.radians(x) for x in paper_data.CALIBRATION_ORIENTATIONS_DEG[key])
    if side == "left":
        rot = -rot
    return gravity_vector(inc, rot) * paper_data.GRAVITY_M_S2


@one_blas_thread
def tune(
    hand,
    set_points=None,
    deviations=None,
    limit_mode="mujoco",
    relaxation_times=None,
    fit_damping=True,
    limit_stiffness_ratio=DEFAULT_LIMIT_STIFFNESS_RATIO,
):
    """Tune a hand (paper 3.1): returns a :class:`TunedHand`.

    hand: a HandGeometry.  set_points / deviations: radians, 23-sequences or
    {dof: value} dicts overriding [NS06] Table 2 (a deviation of None = untuned).
    relaxation_times: {"wrist_flexion", "wrist_deviation", "fingers"} seconds,
    default Table 1.  Raises TuningError naming the DOF when a deviation cannot
    be produced by gravity.
    """
    t_start = time.perf_counter()
    validate(hand)
    if limit_mode not in mjcf.LIMIT_MODES:
        raise TuningError(f"The limit mode must be one of {', '.join(mjcf.LIMIT_MODES)}, not {limit_mode!r}.")
    if not (math.isfinite(limit_stiffness_ratio) and limit_stiffness_ratio >= 1):
        raise TuningError("The limit stiffness ratio must be a finite number of at least 1.")
    qd = np.array(_as_vector(set_points, default_rest_angles(), "set points"), dtype=float)
    dev = _as_vector(deviations, default_deviations(), "deviations")
    ranges = np.array(joint_ranges())
    for i, name in enumerate(DOF_NAMES):
        if not math.isfinite(qd[i]):
            raise TuningError(f"The set point of {name} is not a finite number.")
        lo, hi = ranges[i]
        if not lo <= qd[i] <= hi:
            raise TuningError(
                f"The set point of {name} ({math.degrees(qd[i]):.1f} deg) is outside its range of motion "
                f"({math.degrees(lo):.0f} to {math.degrees(hi):.0f} deg)."
            )
        if dev[i] is not None:
            if calibration_of(name) is None:
                raise TuningError(f"{name} is not tuned by the method, so it cannot take a deviation.")
            if not math.isfinite(dev[i]):
                raise TuningError(f"The deviation of {name} is not a finite number.")
            if abs(dev[i]) < MIN_DEVIATION:
                raise TuningError(
                    f"The deviation of {name} ({math.degrees(dev[i]):.2f} deg) is too small to tune: "
                    "its stiffness would be effectively infinite."
                )
            obs = qd[i] + dev[i]
            if not lo <= obs <= hi:
                raise TuningError(
                    f"The observed angle of {name} (set point + deviation = {math.degrees(obs):.1f} deg) "
                    f"is outside its range of motion ({math.degrees(lo):.0f} to {math.degrees(hi):.0f} deg)."
                )
    tuned = np.array([d is not None for d in dev])
    observed = np.array([qd[i] + (dev[i] or 0.0) for i in range(N_DOF)])
    base = TunedHand(
        geometry=hand,
        set_points=tuple(qd),
        stiffness=tuple(np.ones(N_DOF)),
        damping=tuple(np.zeros(N_DOF)),
        damping_factors={},
        ranges=tuple(map(tuple, ranges)),
        limit_mode=limit_mode,
        limit_stiffness_ratio=limit_stiffness_ratio,
        deviations=tuple(dev),
    )
    tree = base.tree
    orientations = {key: calibration_gravity(key, hand.side) for key in paper_data.TUNED_IN}
    members = {
        key: np.array([tuned[i] and calibration_of(n) == key for i, n in enumerate(DOF_NAMES)])
        for key in orientations
    }

    ks = _initial_stiffness(tree, qd, observed, tuned)
    iterations = 0
    for iterations in range(1, 201):
        new = ks.copy()
        for key, G in orientations.items():
            fixed = members[key]
            if not fixed.any():
                continue
            q0 = np.where(fixed, observed, qd)
            k_lim = ks * limit_stiffness_ratio
            q, ok, _ = equilibrium(tree, G, qd, ks, ranges, limit_mode, k_lim, q0=q0, fixed=fixed)
            tau = tree.gravity_torques(q, G)[0]
            tau_max = _max_gravity_torque(tree, q)[0]
            for i in np.nonzero(fixed)[0]:
                travel = observed[i] - qd[i]
                if tau[i] * travel <= 0 or abs(tau[i]) < MIN_TORQUE_FRACTION * tau_max[i]:
                    raise TuningError(_cannot_produce(DOF_NAMES[i], travel, key, tau[i], tau_max[i]))
                new[i] = tau[i] / travel
        new = _untuned_stiffness(tree, qd, new, tuned)
        change = np.max(np.abs(new - ks) / ks)
        ks = new
        if change < 1e-12:
            break
    else:
        raise TuningError("The stiffness tuning did not converge; check the set points and deviations.")
    if not np.all(np.isfinite(ks)) or np.any(ks <= 0):
        raise TuningError("The tuning produced a non-positive stiffness; check the set points and deviations.")

    hand_k = replace(base, stiffness=tuple(ks))
    residuals = calibration_residuals(hand_k, observed, members)
    times = dict(paper_data_times(relaxation_times))
    if fit_damping:
        factors, measured = fit_damping_factors(hand_k, times)
    else:
        factors = {g: 0.2 for g in DAMPING_GROUPS}
        measured = {}
    kd = np.array([factors[damping_group(n)] * ks[i] for i, n in enumerate(DOF_NAMES)])
    report = {
        "hand_mass_kg": mjcf.hand_mass(mjcf.compile_model(hand_k.mjcf("fixed"))),
        "stiffness_iterations": iterations,
        "calibration_residual_deg": {k: v for k, v in residuals.items()},
        "max_calibration_residual_deg": max((abs(v) for v in residuals.values()), default=0.0),
        "damping_factors_s": factors,
        "relaxation_time_target_s": times,
        "relaxation_time_simulated_s": measured,
        "settle_band": SETTLE_BAND,
        "limit_mode": limit_mode,
        "stiffness_N_m_per_rad": {n: float(ks[i]) for i, n in enumerate(DOF_NAMES)},
        "tuning_seconds": time.perf_counter() - t_start,
    }
    return replace(hand_k, damping=tuple(kd), damping_factors=factors, report=report)


def paper_data_times(relaxation_times):
    times = {k: v[0] for k, v in paper_data.TABLE1_RELAXATION_S.items()}
    if relaxation_times:
        for k, v in relaxation_times.items():
            if k not in times:
                raise TuningError(f"Unknown relaxation time {k!r}; use wrist_flexion, wrist_deviation or fingers.")
            if not (math.isfinite(v) and 0.05 <= v <= 5.0):
                raise TuningError(f"The relaxation time of {k} must be between 0.05 and 5 s, not {v!r}.")
            times[k] = float(v)
    return times


def _cannot_produce(name, travel, key, tau, tau_max):
    where = key.replace("_", " ")
    if abs(tau) < MIN_TORQUE_FRACTION * tau_max:
        why = f"gravity exerts almost no torque on it there ({tau:+.2g} N m)"
    else:
        why = f"gravity pulls it the other way there ({tau:+.2g} N m)"
    return (
        f"Gravity cannot produce the deviation of {name} ({math.degrees(travel):+.1f} deg) "
        f"in the '{where}' calibration orientation: {why}."
    )


def _max_gravity_torque(tree, q):
    """Largest gravity torque each joint could feel at pose q, over all gravity directions."""
    return np.linalg.norm(tree.torque_levers(q), axis=-1) * paper_data.GRAVITY_M_S2


def _initial_stiffness(tree, qd, observed, tuned):
    tau_max = _max_gravity_torque(tree, qd)[0]
    ks = np.where(tuned, tau_max / np.maximum(np.abs(observed - qd), MIN_DEVIATION), 1.0)
    return _untuned_stiffness(tree, qd, np.maximum(ks, 1e-6), tuned)


def _untuned_stiffness(tree, qd, ks, tuned):
    ks = ks.copy()
    tau_max = _max_gravity_torque(tree, qd)[0]
    partner = {f"{f}_mcp_abduction": f"{f}_mcp_flexion" for f in FINGERS}
    partner["thumb_cmc_rotation"] = "thumb_cmc_flexion"
    for i, name in enumerate(DOF_NAMES):
        if tuned[i]:
            continue
        floor = ks[DOF_INDEX[partner[name]]] if name in partner else float(np.median(ks[tuned])) if tuned.any() else 1.0
        ks[i] = max(tau_max[i] / UNTUNED_MAX_DEFLECTION, floor)
    return ks


def calibration_residuals(hand, observed, members):
    """Free steady state in each calibration orientation minus the observed angles (degrees)."""
    tree = hand.tree
    out = {}
    for key, mask in members.items():
        if not mask.any():
            continue
        G = calibration_gravity(key, hand.side)
        q = equilibrium(
            tree, G, hand.set_points, hand.stiffness, hand.ranges, hand.limit_mode, hand.limit_stiffness
        )[0][0]
        for i in np.nonzero(mask)[0]:
            out[DOF_NAMES[i]] = float(np.degrees(q[i] - observed[i]))
    return out


# --- damping -----------------------------------------------------------------


def release_test(hand, test):
    """Start pose, final relaxed pose, gravity and watched DOFs of a release test."""
    qd = np.asarray(hand.set_points)
    ranges = np.asarray(hand.ranges)
    if test == "fingers":
        G = calibration_gravity("hanging", hand.side)
        held = np.array([n in FINGER_FLEXIONS for n in DOF_NAMES])
        start = qd + LOOSE_FIST_FRACTION * (ranges[:, 1] - qd)
    else:
        G = calibration_gravity("palm_down" if test == "wrist_flexion" else "thumb_up", hand.side)
        held = np.array([n == test for n in DOF_NAMES])
        start = qd.copy()  # the wrist held straight: its neutral angle is the set point 0
        start[DOF_INDEX[test]] = 0.0
    k_lim = hand.limit_stiffness
    args = (hand.tree, G, hand.set_points, hand.stiffness, hand.ranges, hand.limit_mode, k_lim)
    q0 = equilibrium(*args, q0=np.where(held, start, qd), fixed=held)[0][0]
    q_end = equilibrium(*args, q0=q0)[0][0]
    return G, q0, q_end, held


def relaxation_time(hand, test, duration=3.0, release=None, sim=None):
    """Simulated time to relaxed pose (s) of a release test: 'wrist_flexion',
    'wrist_deviation' or 'fingers' (see the module doc for the definition).

    ``release`` (:func:`release_test`'s result) and ``sim`` (a fixed-forearm
    HandSim of this hand's geometry, set to its damping here) may be passed in
    by a caller that times the same test many times.
    """
    from .physics.dynamics import HandSim

    G, q0, q_end, held = release_test(hand, test) if release is None else release
    if sim is None:
        sim = HandSim(hand, forearm="fixed")
    else:
        sim.set_damping(hand.damping)
    sim.set_gravity(G)
    sim.set_state(q0)
    err0 = float(np.linalg.norm((q0 - q_end)[held]))
    if err0 <= 0:
        return 0.0
    record_every = 2
    quiet = int(round(0.25 / (mjcf.TIMESTEP * record_every)))

    def settled(k, q):
        # Stop once the motion has stayed well inside the band for 0.25 s.
        if k < quiet:
            return False
        tail = np.linalg.norm((q[-quiet:] - q_end)[:, held], axis=1)
        return bool(np.all(tail < 0.5 * SETTLE_BAND * err0))

    t, q = sim.run_released(duration, record_every=record_every, stop=settled)
    err = np.linalg.norm((q - q_end)[:, held], axis=1)
    outside = np.nonzero(err > SETTLE_BAND * err0)[0]
    if len(outside) == 0:
        return 0.0
    k = outside[-1]
    if k == len(err) - 1:
        return math.inf  # never settled within the window
    # Linear interpolation of the band crossing between the two samples.
    e1, e2 = err[k], err[k + 1]
    frac = (e1 - SETTLE_BAND * err0) / (e1 - e2) if e1 != e2 else 0.0
    return float(t[k] + frac * (t[k + 1] - t[k]))


def _with_factors(hand, factors):
    ks = np.asarray(hand.stiffness)
    kd = np.array([factors[damping_group(n)] * ks[i] for i, n in enumerate(DOF_NAMES)])
    out = replace(hand, damping=tuple(kd), damping_factors=dict(factors))
    object.__setattr__(out, "_tree", hand.tree)  # damping does not change the statics
    return out


def fit_damping_factors(hand, targets, tolerance=0.002):
    """Fit the three damping factors (s) to the target relaxation times.

    Each factor is searched on the overdamped side, where the settling time
    grows monotonically with damping; two passes absorb the small coupling
    between the wrist and finger releases.  Returns (factors, simulated times).
    """
    from .physics.dynamics import HandSim

    factors = {g: 0.2 for g in DAMPING_GROUPS}
    test_of = {"wrist_flexion": "wrist_flexion", "wrist_deviation": "wrist_deviation", "hand": "fingers"}
    # The release tests' start and end poses are statics (no damping), and one
    # compiled model serves every trial: only its damping changes.
    releases = {test: release_test(hand, test) for test in test_of.values()}
    sim = HandSim(hand, forearm="fixed")

    def timed(trial, test, duration=3.0):
        return relaxation_time(_with_factors(hand, trial), test, duration, releases[test], sim)

    for _pass in range(2):
        for group, test in test_of.items():
            target = targets[test]

            def settle(f):
                trial = dict(factors)
                trial[group] = f
                return timed(trial, test, duration=max(3.0, 4 * target))

            f_lo, f_hi, s_lo, s_hi = _bracket(settle, target, test)
            # Illinois regula falsi on the monotone bracket.
            side = 0
            f, s = f_lo, s_lo
            for _ in range(40):
                f = f_hi - (s_hi - target) * (f_hi - f_lo) / (s_hi - s_lo)
                s = settle(f)
                if abs(s - target) < tolerance:
                    break
                if s > target:
                    f_hi, s_hi = f, s
                    if side == -1:
                        s_lo = target + (s_lo - target) / 2
                    side = -1
                else:
                    f_lo, s_lo = f, s
                    if side == 1:
                        s_hi = target + (s_hi - target) / 2
                    side = 1
            factors[group] = float(f)
    measured = {test: timed(factors, test) for test in test_of.values()}
    return factors, measured


def _bracket(settle, target, test):
    """(f_lo, f_hi, s_lo, s_hi) with settle(f_lo) < target < settle(f_hi), on the overdamped side."""
    f = max(target / 2.0, 1e-3)
    s = settle(f)
    if s < target:
        while s < target:
            f_prev, s_prev = f, s
            f *= 2.0
            s = settle(f)
            if f > 1e3:
                raise TuningError(f"Could not fit the {test.replace('_', ' ')} damping to {target:.2f} s.")
        return f_prev, f, s_prev, s
    # Too slow: less damping, until fast enough -- unless the time starts to grow
    # again (under-damped ringing), in which case the target is out of reach.
    while True:
        f_prev, s_prev = f, s
        f /= 1.5
        s = settle(f)
        if s < target:
            return f, f_prev, s, s_prev
        if s > s_prev or f < 1e-5:
            raise TuningError(
                f"The {test.replace('_', ' ')} cannot relax as fast as {target:.2f} s with this hand "
                f"(fastest about {min(s, s_prev):.2f} s)."
            )


def scaled_stiffness(hand, wrist=1.0, thumb=1.0, fingers=1.0):
    """The hand with stiffness (and damping, keeping the timing factor) scaled per group."""
    scale = {"wrist": wrist, "thumb": thumb, "fingers": fingers}
    for k, v in scale.items():
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0.05 <= v <= 100.0):
            raise TuningError(f"The {k} stiffness scale must be between 0.05 and 100, not {v!r}.")
    f = np.array([scale[dof_group(n)] for n in DOF_NAMES])
    return replace(
        hand,
        stiffness=tuple(np.asarray(hand.stiffness) * f),
        damping=tuple(np.asarray(hand.damping) * f),
        report=dict(hand.report, stiffness_scale=scale),
    )
