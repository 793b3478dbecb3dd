"""Static equilibrium of the PD hand under gravity: the relaxed pose itself.

At rest the PD torque balances gravity (paper eq. 1 with zero velocity):
    ks (qd - q) + tau_g(q) + tau_lim(q) = 0.
The system is conservative, so the equilibrium MuJoCo settles to is a minimum
of the potential V(q) = U_gravity(q) + 1/2 sum ks (q - qd)^2 (+ the paper's
penalty springs, or hard bounds for MuJoCo limits).  It is found here by
projected Newton on V with an Armijo line search, for many configurations at
once, with the exact gravity Hessian from :mod:`tree`.
"""

import numpy as np

from ..hand.dofs import N_DOF

try:
    # NumPy's batched Cholesky kernel itself: a matrix it cannot factor comes
    # back as NaNs instead of failing the whole batch (numpy.linalg.cholesky
    # raises for the stack).  Private, so the public route below stays.
    from numpy.linalg._umath_linalg import cholesky_lo as _cholesky_lo
except ImportError:  # pragma: no cover - depends on the NumPy build
    _cholesky_lo = None

MAX_ITERATIONS = 60
STEP_TOLERANCE = 1e-11  # rad
# A member is at rest once every free joint torque is below this fraction of the hand's largest
# gravity torque (Tree.torque_scale: its wrist's, 0.30 N m for the default adult hand, where it
# is 0.9e-8 N m).  Relative, so a character's size changes neither the accuracy nor the work:
# gravity torques grow with the fourth power of the hand's size (an absolute 1e-8 N m was a
# thousand times looser on a 2 cm hand than on a 20 cm one, and 200 times tighter on a 50 cm
# one, whose builds took 60 % longer).
GRADIENT_TOLERANCE = 3e-8


def _penalty(q, lo, hi, k_lim):
    below = q < lo
    above = q > hi
    grad = np.where(below, k_lim * (q - lo), 0.0) + np.where(above, k_lim * (q - hi), 0.0)
    hess = np.where(below | above, k_lim, 0.0)
    energy = 0.5 * np.sum(np.where(below, k_lim * (q - lo) ** 2, 0.0) + np.where(above, k_lim * (q - hi) ** 2, 0.0), axis=-1)
    return energy, grad, hess


def equilibrium(
    tree,
    gravity,
    set_points,
    stiffness,
    ranges,
    limit_mode="mujoco",
    limit_stiffness=None,
    q0=None,
    fixed=None,
    max_iterations=MAX_ITERATIONS,
    bound=None,
    gravity_rate=None,
    springs=None,
    extra=None,
):
    """Local static equilibria (the minimum of V nearest ``q0``) for N gravity vectors.

    gravity: (N,3) or (3,) in the forearm frame (m/s^2).  set_points,
    stiffness: (23,).  ranges: (23,2).  fixed: optional (23,) bool mask of DOFs
    held at their ``q0`` value (used by the tuning).  q0: (N,23) or (23,) start.
    bound: optional (centres (N,23), radii (N,)): a member whose pose moves
    farther than its radius from its centre stops there, unconverged (a probe
    that has left the branch it asked about need not go on).
    gravity_rate: optional (N,3) dG/ds: the equilibria's tangents dq/ds (see
    :func:`tangents`) come back too, from the last evaluation of the tree.
    springs: the physiological passive law (:class:`.passive.TendonSprings`) in
    place of the paper's linear springs (``stiffness`` is then unused; the set
    points are still the default start).
    extra: a term of these N rows added to the potential (its ``evaluate(q, rows)`` gives
    (torques (n,23), their Jacobian (n,23,23), energy (n,)) of the rows asked), such as the
    active muscles of :mod:`.muscles`; or None.
    Returns (q (N,23), converged (N,) bool, residual (N,) max free-joint torque[, tangents]).
    """
    G_all = np.atleast_2d(np.asarray(gravity, dtype=float))
    N = max(G_all.shape[0], 1 if q0 is None else np.atleast_2d(q0).shape[0])
    G_all = np.broadcast_to(G_all, (N, 3))
    qd = np.asarray(set_points, dtype=float)
    ks = np.asarray(stiffness, dtype=float)
    rng = np.asarray(ranges, dtype=float)
    lo, hi = rng[:, 0], rng[:, 1]
    fixed = np.zeros(N_DOF, dtype=bool) if fixed is None else np.asarray(fixed, dtype=bool)
    any_fixed = bool(fixed.any())
    q_all = np.broadcast_to(qd if q0 is None else np.asarray(q0, dtype=float), (N, N_DOF)).copy()
    hard = limit_mode == "mujoco"
    k_lim = np.zeros(N_DOF) if limit_stiffness is None else np.asarray(limit_stiffness, dtype=float)
    if hard:
        q_all = np.where(fixed, q_all, np.clip(q_all, lo, hi))

    statics = _by_rows(tree.statics)
    if springs is not None:
        # The physiological law joins gravity in the tree's outputs (torques, their
        # Jacobian, the potential), evaluated once per pose with them; the linear
        # springs' terms below then vanish.
        statics = _by_rows(with_springs(tree, springs))
        ks = np.zeros(N_DOF)
    if extra is not None:
        statics = _with_extra(statics, extra)

    def V_of(qq, U):
        V = U + 0.5 * np.sum(ks * (qq - qd) ** 2, axis=-1)
        if not hard:
            V = V + _penalty(qq, lo, hi, k_lim)[0]
        return V

    # Torques, their Jacobian and the potential at the current poses.  The line
    # search evaluates all three at its trial point, so an accepted step has
    # them ready for the next iteration: one tree evaluation per Newton step.
    rated = gravity_rate is not None
    every = np.arange(N)
    if rated:
        Gr_all = np.broadcast_to(np.asarray(gravity_rate, dtype=float), (N, 3))
        tau_all, J_all, U_all, R_all = statics(q_all, G_all, Gr_all, rows=every)
    else:
        tau_all, J_all, U_all = statics(q_all, G_all, rows=every)
    tolerance = GRADIENT_TOLERANCE * tree.torque_scale
    todo = np.arange(N)  # samples still iterating
    definite = np.ones(N, dtype=bool)  # Hessian positive definite at the last iteration
    for _ in range(max_iterations):
        if len(todo) == 0:
            break
        # Members already at rest leave before their Hessian is built: most
        # solves end here, one quadratic step after the last real move.
        g, active = _free_gradient(tau_all[todo], q_all[todo], qd, ks, lo, hi, hard, k_lim, fixed)
        resting = np.max(np.abs(g), axis=1) < tolerance
        if resting.any():
            keep = ~resting
            todo, g, active = todo[keep], g[keep], active[keep]
            if len(todo) == 0:
                break
        q, G = q_all[todo], G_all[todo]
        n = len(todo)
        Hf = _free_hessian(J_all[todo], ks, active, hard, q, lo, hi, k_lim)
        step, definite[todo] = _newton_step(Hf, g, definite[todo])
        step = np.where(active, 0.0, step)
        V0 = V_of(q, U_all[todo])
        slope = np.sum(g * step, axis=1)
        alpha = np.ones(n)
        moved = np.zeros(n)
        pending = np.ones(n, dtype=bool)
        for _ls in range(40):
            idx = np.nonzero(pending)[0]
            if len(idx) == 0:
                break
            trial = q[idx] + alpha[idx, None] * step[idx]
            if hard:
                trial = np.where(fixed, trial, np.clip(trial, lo, hi)) if any_fixed else np.clip(trial, lo, hi)
            if rated:
                t_tau, t_J, t_U, t_R = statics(trial, G[idx], Gr_all[todo[idx]], rows=todo[idx])
            else:
                t_tau, t_J, t_U = statics(trial, G[idx], rows=todo[idx])
            ok = V_of(trial, t_U) <= V0[idx] + 1e-4 * alpha[idx] * slope[idx] + 1e-13 * np.abs(V0[idx])
            took = idx[ok]
            moved[took] = np.max(np.abs(trial[ok] - q[took]), axis=1)
            at = todo[took]
            q_all[at], tau_all[at], J_all[at], U_all[at] = trial[ok], t_tau[ok], t_J[ok], t_U[ok]
            if rated:
                R_all[at] = t_R[ok]
            pending[took] = False
            alpha[idx[~ok]] *= 0.5
        done = moved < STEP_TOLERANCE
        if bound is not None:
            done |= np.max(np.abs(q_all[todo] - bound[0][todo]), axis=1) > bound[1][todo]
        todo = todo[~done]
    g_all, active = _free_gradient(tau_all, q_all, qd, ks, lo, hi, hard, k_lim, fixed)
    residual = np.max(np.abs(g_all), axis=1)
    converged = residual < 10 * tolerance
    if not rated:
        return q_all, converged, residual
    Hf = _free_hessian(J_all, ks, active, hard, q_all, lo, hi, k_lim)
    return q_all, converged, residual, _tangent_solve(Hf, np.where(active, 0.0, R_all))


def with_springs(tree, springs):
    """``tree.statics`` with the passive springs' torques, Hessian and energy added in."""

    def statics(q, gravity, gravity_rate=None):
        out = tree.statics(q, gravity) if gravity_rate is None else tree.statics(q, gravity, gravity_rate)
        energy, torques, hessian = springs.evaluate(q)
        return (out[0] + torques, out[1] - hessian, out[2] + energy) + tuple(out[3:])

    return statics


def _by_rows(statics):
    """``statics`` taking (and ignoring) the rows of the batch it is asked about."""
    def by_rows(q, gravity, *rate, rows=None):
        return statics(q, gravity, *rate)

    return by_rows


def _with_extra(statics, extra):
    """``statics`` with the ``extra`` term of those rows added in (see :func:`equilibrium`)."""
    def with_extra(q, gravity, *rate, rows=None):
        out = statics(q, gravity, *rate, rows=rows)
        torques, jacobian, energy = extra.evaluate(q, rows)
        return (out[0] + torques, out[1] + jacobian, out[2] + energy) + tuple(out[3:])

    return with_extra


def _free_gradient(tau, q, qd, ks, lo, hi, hard, k_lim, fixed):
    """Gradient of V on the free DOFs and which DOFs are active: (g, active).

    Active DOFs (fixed, or pressed onto a hard limit) get a zero gradient.
    """
    grad = -tau + ks * (q - qd)
    if hard:
        active = ((q <= lo + 1e-12) & (grad > 0)) | ((q >= hi - 1e-12) & (grad < 0))
        if fixed.any():
            active |= fixed
    else:
        grad = grad + _penalty(q, lo, hi, k_lim)[1]
        active = np.broadcast_to(fixed, q.shape).copy()
    return np.where(active, 0.0, grad), active


def _free_hessian(J, ks, active, hard, q, lo, hi, k_lim):
    """Hessian of V with an identity row and column for each active DOF, so a
    Newton step or a tangent leaves them be."""
    diag = np.arange(N_DOF)
    Hf = -J
    Hf[:, diag, diag] += ks
    if not hard:
        Hf[:, diag, diag] += _penalty(q, lo, hi, k_lim)[2]
    if active.any():
        keep = (~active).astype(float)
        Hf *= keep[:, :, None]
        Hf *= keep[:, None, :]
        Hf[:, diag, diag] += active
    return Hf


def tangents(tree, q, gravity, gravity_rate, set_points, stiffness, ranges, limit_mode="mujoco",
             limit_stiffness=None, springs=None):
    """dq/ds (N,23) of equilibria q (N,23) as gravity changes at ``gravity_rate`` = dG/ds (N,3).

    Differentiating ks (q - qd) - tau(q, G) = 0: H dq/ds = tau(q, dG/ds) on the
    free DOFs (tau is linear in G); DOFs held on a limit stay there.  Where H
    is singular (at a fold) the tangent is not finite: NaN rows (near one, very large).
    """
    q = np.atleast_2d(np.asarray(q, dtype=float))
    rng = np.asarray(ranges, dtype=float)
    k_lim = np.zeros(N_DOF) if limit_stiffness is None else np.asarray(limit_stiffness, dtype=float)
    statics = tree.statics if springs is None else with_springs(tree, springs)
    tau, J, _, tau_rate = statics(q, gravity, gravity_rate)
    lo, hi, hard = rng[:, 0], rng[:, 1], limit_mode == "mujoco"
    ks = np.asarray(stiffness, dtype=float) if springs is None else np.zeros(N_DOF)
    _, active = _free_gradient(tau, q, np.asarray(set_points, dtype=float), ks, lo, hi, hard, k_lim,
                               np.zeros(N_DOF, dtype=bool))
    Hf = _free_hessian(J, ks, active, hard, q, lo, hi, k_lim)
    return _tangent_solve(Hf, np.where(active, 0.0, tau_rate))


def _tangent_solve(Hf, rhs):
    """Hf^-1 rhs per member; NaN rows where Hf is singular."""
    try:
        out = np.linalg.solve(Hf, rhs[:, :, None])[:, :, 0]
    except np.linalg.LinAlgError:  # an exactly singular member: solve them one by one
        out = np.full(rhs.shape, np.nan)
        for n in range(len(rhs)):
            try:
                out[n] = np.linalg.solve(Hf[n], rhs[n])
            except np.linalg.LinAlgError:
                pass
    out[~np.all(np.isfinite(out), axis=1)] = np.nan
    return out


def _positive_definite(H):
    """(N,) bool: which stacked matrices are positive definite.

    With NumPy's Cholesky kernel, one factorization of the stack; otherwise
    (numpy.linalg.cholesky fails a whole batch) halving a failing batch finds
    its few indefinite members, and small batches are settled by eigenvalues.
    """
    if _cholesky_lo is not None and len(H):
        with np.errstate(invalid="ignore"):
            L = _cholesky_lo(H, signature="d->d")
        diag = np.arange(H.shape[-1])
        return np.all(np.isfinite(L[:, diag, diag]), axis=1)
    try:
        np.linalg.cholesky(H)
        return np.ones(len(H), dtype=bool)
    except np.linalg.LinAlgError:
        pass
    if len(H) <= 32:
        return np.linalg.eigvalsh(H)[:, 0] > 0.0
    half = len(H) // 2
    return np.concatenate([_positive_definite(H[:half]), _positive_definite(H[half:])])


def _newton_step(H, g, hint):
    """Descent directions for stacked Hessians ``H`` and gradients ``g``.

    Newton where H is positive definite, else eigenvalue-modified Newton.
    ``hint``: which members were positive definite at the last iteration: a
    batched Cholesky of those confirms them all at once (an eigenvalue
    decomposition of every member, whenever one of them is indefinite,
    would cost more than the rest of the iteration).  Returns (steps, which
    members are positive definite now).
    """
    pd = np.asarray(hint, dtype=bool).copy()
    step = np.empty_like(g)
    idx = np.nonzero(pd)[0]
    if len(idx):
        ok = _positive_definite(H[idx])
        pd[idx[~ok]] = False
        idx = idx[ok]
        if len(idx):
            step[idx] = -np.linalg.solve(H[idx], g[idx][:, :, None])[:, :, 0]
    bad = np.nonzero(~pd)[0]
    if len(bad):
        # Where gravity out-pulls the springs (H indefinite), flip and floor the
        # eigenvalues so the step still goes downhill (where they are all
        # positive this is the Newton step itself).
        w, V = np.linalg.eigh(H[bad])
        pd[bad] = w[:, 0] > 0.0
        floor = 1e-6 * np.maximum(np.max(np.abs(w), axis=1, keepdims=True), 1e-12)
        w = np.maximum(np.abs(w), floor)
        step[bad] = -np.matmul(V, (np.matmul(g[bad][:, None, :], V)[:, 0] / w)[:, :, None])[:, :, 0]
    return step, pd


def newton_polish(tree, gravity, set_points, stiffness, ranges, limit_mode="mujoco", limit_stiffness=None,
                  q0=None, springs=None, step_limit=1e-3):
    """One Newton step on V from poses ``q0`` (N,23) near their equilibria, taken without a
    line search where it is safe: (q (N,23), accepted (N,) bool, starts (N,23)).

    A member is accepted where its Hessian is positive definite, its step below ``step_limit``
    (rad), no free joint would reach a limit and every joint pressed onto a hard limit stays
    pressed by the quadratic model.  There Newton's method converges quadratically: the pose
    after the step is within about ``step_limit`` squared (times the Hessian's relative change
    per radian) of the equilibrium, and the evaluation that would confirm it, half a solve's
    work, is saved.  For the members not accepted, ``starts`` are where :func:`equilibrium`
    best starts: after the step (clipped to the ranges) where the Hessian is positive definite
    and the step below ten times the limit, else where they were.
    """
    q = np.atleast_2d(np.asarray(q0, dtype=float)).copy()
    N = q.shape[0]
    G = np.broadcast_to(np.atleast_2d(np.asarray(gravity, dtype=float)), (N, 3))
    qd = np.asarray(set_points, dtype=float)
    rng = np.asarray(ranges, dtype=float)
    lo, hi = rng[:, 0], rng[:, 1]
    hard = limit_mode == "mujoco"
    k_lim = np.zeros(N_DOF) if limit_stiffness is None else np.asarray(limit_stiffness, dtype=float)
    if springs is not None:
        statics, ks = with_springs(tree, springs), np.zeros(N_DOF)
    else:
        statics, ks = tree.statics, np.asarray(stiffness, dtype=float)
    if hard:
        q = np.clip(q, lo, hi)
    tau, J, _ = statics(q, G)
    g, active = _free_gradient(tau, q, qd, ks, lo, hi, hard, k_lim, np.zeros(N_DOF, dtype=bool))
    free = ~active
    # A free joint must start and end strictly inside its range (on a limit it would be
    # free to leave it, or the penalty's piecewise terms would change under the step).
    inside = np.all(~free | ((q > lo) & (q < hi)), axis=1)
    Hf = _free_hessian(J, ks, active, hard, q, lo, hi, k_lim)
    step, pd = _newton_step(Hf, g, np.ones(N, dtype=bool))
    step = np.where(active, 0.0, step)
    trial = q + step
    inside &= np.all(~free | ((trial > lo) & (trial < hi)), axis=1)
    accepted = pd & inside & (np.max(np.abs(step), axis=1) < step_limit)
    if active.any():
        # The model's gradient on each pressed joint after the step must still press it.
        full = -tau + ks * (q - qd)
        H = _free_hessian(J, ks, np.zeros_like(active), hard, q, lo, hi, k_lim)
        after = full + np.matmul(H, step[:, :, None])[:, :, 0]
        pressing = np.where(q <= lo + 1e-12, after > 0.0, after < 0.0)
        accepted &= np.all(free | pressing, axis=1)
    nearby = pd & (np.max(np.abs(step), axis=1) < 10.0 * step_limit)
    starts = np.where(nearby[:, None], np.clip(trial, lo, hi) if hard else trial, q)
    q[accepted] = trial[accepted]
    return q, accepted, starts
