"""Active muscles: a hand under tension holds the animator's keyed pose, released it relaxes.

At tension ``t_j`` (0..1, per DOF: the hand's tension times its part's hold) the muscles pull
each joint toward a set point that moves from the relaxed pose ``r`` (the lookup's, at the
forearm's orientation) to the keyed pose ``k``, with a stiffness that rises from nothing to
the held hand's, and balance the passive tissue there::

    s = r + t (k - r)
    tau_active = t (K (s - q) - B qdot) - (P(s) - P(r)) - t P(r)

``P`` is the passive joint torque (the paper's linear springs or the physiological law): the
muscles balance what the tissue pulls more at the set point than at the relaxed pose, and in
proportion to the tension what it held there (gravity, at the relaxed pose).  At
tension 1 the muscles balance the tissue at the key, so without gravity the key is an
equilibrium exactly and under gravity the hand sags from it by gravity's torque over its
stiffness ``K + K_passive`` (a few degrees, see below); at tension 0 nothing is added (the
relaxed hand, as it was); between, the hand moves nearly in proportion to the tension (the set
point moves linearly and the tissue is balanced along the way), so a linear ramp of tension
is an even motion, not one that waits and then snaps.  Stiffness and damping rise in
proportion to tension: muscle stiffness is proportional to muscle force, through the origin
([Hop13] in :mod:`..hand.paper_data`), and both the stiffness and the damping of a finger
joint rise with isometric contraction ([BM90]).

What tension 1 is (:func:`hold_muscles`): each joint stiff enough that gravity, in the worst
forearm orientation, turns it at most :data:`HOLD_SAG_DEG` from its key (its subtree's
largest gravity torque over that angle), and never less stiff than its passive mid-range
stiffness (the hold at least doubles it).  For the default adult hand that is about 6 N m/rad
at the wrist and 0.3 N m/rad at an index MCP.  The damping keeps the passive joint's damping
ratio ([Tsa23]: 0.56-0.69 in free release) as the stiffness rises, ``B = B_p (sqrt(1 + K /
K_p) - 1)``, so a held hand is neither springier nor more sluggish than a relaxed one; a
release (tension to 0) leaves the passive damping fitted to Table 1's release times alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..hand.dofs import DOF_NAMES, FINGERS, N_DOF
from ..hand.paper_data import GRAVITY_M_S2

# Gravity turns a joint at most this far from its key at tension 1 (the worst orientation).
HOLD_SAG_DEG = 3.0
# A key is held at least this far inside its joint's range.
KEY_MARGIN_DEG = 1.0
# The groups a hand's hold is set per (tension x hold is each DOF's tension).
HOLD_GROUPS = ("wrist", "thumb") + FINGERS


def hold_group(name: str) -> str:
    """The hold group of a DOF name: 'wrist', 'thumb' or its finger."""
    return name.split("_", 1)[0]


HOLD_GROUP_OF_DOF = np.array([HOLD_GROUPS.index(hold_group(n)) for n in DOF_NAMES])


def dof_tension(tension: np.ndarray, hold: np.ndarray) -> np.ndarray:
    """Per-DOF tension (N,23) from a hand's tension (N,) and its groups' hold (N,6), each
    clamped to 0..1 (a NaN counts as 0: the relaxed hand)."""
    t = np.nan_to_num(np.clip(np.asarray(tension, dtype=float), 0.0, 1.0), nan=0.0)
    h = np.nan_to_num(np.clip(np.asarray(hold, dtype=float), 0.0, 1.0), nan=0.0)
    return t[:, None] * h[:, HOLD_GROUP_OF_DOF]


@dataclass(frozen=True)
class Muscles:
    """A hand's muscles at tension 1, per DOF (DOF_NAMES order): ``stiffness`` N m/rad and
    ``damping`` N m s/rad, added to the passive joint's."""

    stiffness: np.ndarray
    damping: np.ndarray


def hold_muscles(hand) -> Muscles:
    """The muscles of a :class:`..tuning.tuned_hand.TunedHand` at tension 1 (see the module doc)."""
    cached = hand.__dict__.get("_muscles")
    if cached is not None:
        return cached
    tree = hand.tree
    levers = tree.torque_levers(np.zeros((1, N_DOF)))[0]  # straight: each joint's longest lever
    gravity_torque = np.linalg.norm(levers, axis=-1) * GRAVITY_M_S2
    passive = np.asarray(hand.stiffness, dtype=float)
    stiffness = np.maximum(gravity_torque / math.radians(HOLD_SAG_DEG), passive)
    damping = np.asarray(hand.damping, dtype=float) * (np.sqrt(1.0 + stiffness / passive) - 1.0)
    out = Muscles(stiffness, damping)
    object.__setattr__(hand, "_muscles", out)
    return out


def passive_torques(hand, q: np.ndarray) -> np.ndarray:
    """The passive joint torques (N,23) of the hand at poses q (N,23): its physiological
    springs', or the paper's linear springs' (the limits apart: keys are kept in range)."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    springs = hand.springs
    if springs is not None:
        return springs.torques(q)
    return np.asarray(hand.stiffness, dtype=float) * (np.asarray(hand.set_points, dtype=float) - q)


def clamped_keys(hand, keys: np.ndarray) -> np.ndarray:
    """Keyed poses (N,23) inside the hand's ranges, KEY_MARGIN_DEG in from their ends (a key at or
    past a joint's end is held just inside it: held on the end itself, gravity would press the
    joint into its limit, which the simulation then resolves at finer steps, frame after frame)."""
    lo, hi = np.asarray(hand.ranges, dtype=float).T
    margin = np.minimum(math.radians(KEY_MARGIN_DEG), 0.1 * (hi - lo))
    return np.clip(np.atleast_2d(np.asarray(keys, dtype=float)), lo + margin, hi - margin)


def set_points(hand, tension: np.ndarray, keys: np.ndarray, relaxed: np.ndarray) -> np.ndarray:
    """The muscles' set points (N,23): from the relaxed poses (N,23) toward the keys (N,23),
    by each DOF's tension (N,23)."""
    r = np.atleast_2d(np.asarray(relaxed, dtype=float))
    return r + np.atleast_2d(tension) * (clamped_keys(hand, keys) - r)


def activation(hand, tension: np.ndarray, keys: np.ndarray, relaxed: np.ndarray) -> np.ndarray:
    """The muscles' actuator controls (N,46) of the simulated hand (see
    :func:`..hand.mjcf._muscle_actuators`): the DOFs' tensions (N,23), then their motors' torque,
    ``t K s`` about the set points ``s`` (:func:`set_points`) plus the feed-forward
    (:func:`feed_forward`)."""
    t = np.atleast_2d(np.asarray(tension, dtype=float))
    r = np.atleast_2d(np.asarray(relaxed, dtype=float))
    return np.concatenate([t, t * hold_muscles(hand).stiffness * set_points(hand, t, keys, r) + feed_forward(hand, t, keys, r)],
                          axis=1)


def feed_forward(hand, tension: np.ndarray, keys: np.ndarray, relaxed: np.ndarray) -> np.ndarray:
    """The muscles' torque (N,23) that balances the passive tissue along the way from the relaxed
    poses to the keys: ``-(P(s) - P(r)) - t P(r)``, the tissue's change at the set points ``s``
    and, in proportion to the tension, what it held at the relaxed pose ``r``.  Zero at tension 0,
    ``-P(k)`` at tension 1 (the key an equilibrium without gravity)."""
    t = np.atleast_2d(np.asarray(tension, dtype=float))
    r = np.atleast_2d(np.asarray(relaxed, dtype=float))
    at_relaxed = passive_torques(hand, r)
    return at_relaxed - passive_torques(hand, set_points(hand, t, keys, r)) - t * at_relaxed


def checked_tension(tension, keys):
    """Checked per-DOF tensions and keys, (N,23) each (a TrajectoryError sentence otherwise)."""
    from ..errors import TrajectoryError

    t = np.atleast_2d(np.asarray(tension, dtype=float))
    k = np.atleast_2d(np.asarray(keys, dtype=float))
    if t.shape[1:] != (N_DOF,) or k.shape != t.shape:
        raise TrajectoryError("Tension needs a tension and a keyed pose of 23 DOFs per frame.")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(k))):
        raise TrajectoryError("A tension or a keyed pose is NaN or infinite.")
    return np.clip(t, 0.0, 1.0), k


@dataclass(frozen=True)
class ActiveTerm:
    """The muscles' potential for N rows, for :func:`.statics.equilibrium`'s ``extra``:
    ``sum_j 1/2 S_j (q_j - s_j)^2 + b_j q_j`` with ``S = t K`` about the set points ``s`` and
    ``b`` minus the feed-forward torque (:func:`feed_forward`), plus a constant torque the caller
    may add (the lookup's residual, see :func:`tensed_poses`)."""

    stiffness: np.ndarray  # (N,23) t K
    centres: np.ndarray  # (N,23) the set points s
    linear: np.ndarray  # (N,23) b

    def evaluate(self, q, rows):
        S, k, b = self.stiffness[rows], self.centres[rows], self.linear[rows]
        d = q - k
        jacobian = np.zeros((len(q), N_DOF, N_DOF))
        diag = np.arange(N_DOF)
        jacobian[:, diag, diag] = -S
        return -S * d - b, jacobian, np.sum(0.5 * S * d * d + b * q, axis=1)


def tensed_poses(hand, gravity: np.ndarray, tension: np.ndarray, keys: np.ndarray, relaxed: np.ndarray,
                 start: np.ndarray = None) -> np.ndarray:
    """The static equilibria (N,23) of the hand's passive joints, gravity and its muscles at
    per-DOF ``tension`` (N,23) about the keyed poses ``keys`` (N,23), for gravity vectors (N,3)
    in the forearm frame (m/s^2), solved from ``relaxed`` (N,23): the relaxed poses there (the
    lookup's).  The relaxed pose is made an exact equilibrium of the relaxed hand first (the
    lookup's small interpolation residual is balanced by a constant torque), so tension 0 gives
    it back exactly and a little tension moves it a little: continuous in tension and in time.
    ``start`` (N,23): where to start solving (a frame's solution a moment before converges in a
    step or two; the equilibrium is the same), else between the relaxed pose and the key.
    Rows with no tension are the relaxed poses as given."""
    from .statics import equilibrium, with_springs

    relaxed = np.atleast_2d(np.asarray(relaxed, dtype=float))
    t = np.atleast_2d(np.asarray(tension, dtype=float))
    out = relaxed.copy()
    rows = np.nonzero(np.any(t > 0.0, axis=1))[0]
    if len(rows) == 0:
        return out
    G = np.broadcast_to(np.atleast_2d(np.asarray(gravity, dtype=float)), relaxed.shape[:1] + (3,))[rows]
    k = clamped_keys(hand, np.atleast_2d(keys)[rows])
    t = t[rows]
    q0 = relaxed[rows]
    args, kwargs = hand.statics_args()
    springs = kwargs["springs"]
    if springs is not None:
        residual = with_springs(hand.tree, springs)(q0, G)[0]
    else:
        residual = hand.tree.statics(q0, G)[0] + np.asarray(hand.stiffness) * (np.asarray(hand.set_points) - q0)
    target = set_points(hand, t, k, q0)
    # The residual balanced as far as the hand is relaxed: tension 0 gives the lookup exactly,
    # tension 1 the muscles' own equilibrium.
    term = ActiveTerm(t * hold_muscles(hand).stiffness, target,
                      (1.0 - t) * residual - feed_forward(hand, t, k, q0))
    start = target if start is None else np.atleast_2d(np.asarray(start, dtype=float))[rows]
    q, converged, _ = equilibrium(hand.tree, G, *args, q0=start, extra=term, **kwargs)
    if not np.all(converged):
        # From the relaxed pose itself where the start nearer the key did not converge.
        bad = np.nonzero(~converged)[0]
        sub = ActiveTerm(term.stiffness[bad], term.centres[bad], term.linear[bad])
        q[bad] = equilibrium(hand.tree, G[bad], *args, q0=q0[bad], extra=sub,
                             max_iterations=1000, **kwargs)[0]
    # Never a NaN pose: a row the solver lost (none seen, on hands from 2 cm to 60 cm) keeps
    # its relaxed pose.
    lost = ~np.all(np.isfinite(q), axis=1)
    q[lost] = q0[lost]
    out[rows] = q
    return out


__all__ = ["ActiveTerm", "HOLD_GROUPS", "HOLD_SAG_DEG", "KEY_MARGIN_DEG", "Muscles", "activation", "checked_tension",
           "clamped_keys", "dof_tension", "feed_forward", "hold_group", "hold_muscles", "passive_torques",
           "set_points", "tensed_poses"]
