"""Batched kinematics and gravity statics of the hand tree, read off a compiled MuJoCo model.

MuJoCo computes one configuration per call; the static solver and the grid
sampler need thousands at once.  This module takes the very same tree
(``body_pos``, ``body_quat``, ``jnt_axis``, masses and centres of mass) out of
the compiled fixed-forearm model and evaluates, for N configurations at once:
gravity torques (identical to MuJoCo's ``qfrc_bias`` at zero velocity; a test
checks it), their exact Jacobian, and the gravitational potential energy.

With ``a_j`` the world axis of joint j, ``r_j = sum_b m_b (c_b - p_j)`` over the
bodies it moves, ``u_j = a_j x r_j`` and gravity ``G``:
    tau_j = u_j . G
    d tau_j / d q_k = (a_k x u_j) . G   if k is j or moves j (an ancestor)
    d tau_j / d q_k = (a_j x u_k) . G   if j moves k (a descendant)
which is symmetric, as the Hessian of a potential must be.
"""

import functools
from dataclasses import dataclass

import numpy as np

from ..hand.dofs import DOF_NAMES, N_DOF
from ..hand.paper_data import GRAVITY_M_S2
from ..rotations import quat_to_matrix, rotation_log


def _turns(axis, angles):
    """(N,3,3) rotations about one unit ``axis`` (3,) by each of ``angles`` (N,): Rodrigues."""
    a = np.asarray(angles, dtype=float)
    x, y, z = axis
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(a)[:, None, None] * K + (1.0 - np.cos(a))[:, None, None] * (K @ K)


def _hinge_angles(local, axes, iterations):
    """(N,K,J) angles of K bodies' J hinges about ``axes`` (K,J,3), applied in order, whose
    products are nearest the rotations ``local`` (N,K,3,3)."""
    N, K, J = local.shape[0], axes.shape[0], axes.shape[1]
    if J == 1:
        # max_theta trace(Rot(theta, a)^T L): sin from the skew part along a, cos from the rest.
        a = axes[:, 0]
        skew = np.stack([local[..., 2, 1] - local[..., 1, 2], local[..., 0, 2] - local[..., 2, 0],
                         local[..., 1, 0] - local[..., 0, 1]], axis=-1)
        sin = np.einsum("nki,ki->nk", skew, a)
        cos = np.trace(local, axis1=-2, axis2=-1) - np.einsum("ki,nkij,kj->nk", a, local, a)
        return np.arctan2(sin, cos)[..., None]
    gram = np.einsum("kji,kli->kjl", axes, axes)
    if J in (2, 3) and np.allclose(gram, np.eye(J), atol=1e-9):
        # Perpendicular hinges (a wrist, an MCP, the thumb's CMC): Euler angles in the hinges' own
        # basis, completed by a third axis (for three hinges: flipped, and its angle with it,
        # where the basis is left-handed).
        third = np.cross(axes[:, 0], axes[:, 1])
        flip = np.ones(K) if J == 2 else np.sign(np.einsum("ki,ki->k", third, axes[:, 2]))
        B = np.stack([axes[:, 0], axes[:, 1], third], axis=-1)  # (K,3,3), columns
        M = np.swapaxes(B, -1, -2)[None] @ local @ B[None]  # = Rx(q1) Ry(q2) Rz(q3)
        q1 = np.arctan2(-M[..., 1, 2], M[..., 2, 2])
        q2 = np.arctan2(M[..., 0, 2], np.hypot(M[..., 1, 2], M[..., 2, 2]))
        if J == 2:
            return np.stack([q1, q2], axis=-1)
        return np.stack([q1, q2, flip * np.arctan2(-M[..., 0, 1], M[..., 0, 0])], axis=-1)
    out = np.empty((N, K, J))
    for k in range(K):
        out[:, k] = _hinge_fit(local[:, k], axes[k], iterations)
    return out


def _hinge_fit(local, axes, iterations):
    """(N,J) angles of J hinges about any ``axes`` (J,3) nearest the rotations ``local`` (N,3,3),
    by Gauss-Newton on the rotation's log."""
    N, J = local.shape[0], len(axes)
    x = np.zeros((N, J))
    for _ in range(iterations):
        turns = [_turns(axes[j], x[:, j]) for j in range(J)]
        M = turns[0]
        for T in turns[1:]:
            M = M @ T
        r = rotation_log(np.swapaxes(M, -1, -2) @ local)  # (N,3), in the body frame
        # d(M)/dq_j in the body frame: the axis a_j carried through the joints after it
        Jac = np.empty((N, 3, J))
        after = np.broadcast_to(np.eye(3), (N, 3, 3))
        for j in range(J - 1, -1, -1):
            Jac[:, :, j] = np.einsum("nji,j->ni", after, axes[j])
            after = turns[j] @ after
        JT = np.swapaxes(Jac, 1, 2)
        step = np.linalg.solve(JT @ Jac + 1e-12 * np.eye(J), JT @ r[:, :, None])[..., 0]
        x = x + step
        if float(np.max(np.abs(step))) < 1e-12:
            break
    return x


def _cross(a, b):
    """a x b over the last axis (3), broadcast; numpy.cross costs several times more on these small stacks."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    np.subtract(a1 * b2, a2 * b1, out=out[..., 0])
    np.subtract(a2 * b0, a0 * b2, out=out[..., 1])
    np.subtract(a0 * b1, a1 * b0, out=out[..., 2])
    return out


def _rows(v, n):
    """v as (n, 3) float rows (broadcast from (3,) if need be)."""
    if isinstance(v, np.ndarray) and v.shape == (n, 3) and v.dtype == float:
        return v
    return np.broadcast_to(np.asarray(v, dtype=float), (n, 3))


@dataclass(frozen=True)
class Tree:
    """The hand's kinematic tree in DOF_NAMES joint order (see module doc)."""

    parent: np.ndarray  # body -> parent body (index into these arrays, -1 for the forearm/world)
    body_R0: np.ndarray  # (B, 3, 3) rest rotation of each body in its parent
    body_p0: np.ndarray  # (B, 3) position of each body in its parent
    body_com: np.ndarray  # (B, 3) centre of mass in the body frame
    body_mass: np.ndarray  # (B,)
    body_joints: tuple  # per body, the DOF indices it carries in application order
    body_names: tuple  # MuJoCo body names, same order as the arrays
    joint_axis: np.ndarray  # (23, 3) axis in its body's frame
    ancestor: np.ndarray  # (23, 23) bool: ancestor[j, k] = joint k is j or moves j
    subtree: np.ndarray  # (23, B) bool: bodies moved by joint j

    @staticmethod
    def from_model(model):
        """Read the tree out of a compiled *fixed-forearm* hand model."""
        jid = [model.joint(n).id for n in DOF_NAMES]
        if any(np.any(model.jnt_pos[j] != 0) for j in jid):
            raise ValueError("hand joints must sit at their body origins")
        bodies = list(range(1, model.nbody))  # skip the world body
        index = {b: i for i, b in enumerate(bodies)}
        parent = np.array([index.get(int(model.body_parentid[b]), -1) for b in bodies])
        dof_of_joint = {j: k for k, j in enumerate(jid)}
        body_joints = []
        for b in bodies:
            js = [dof_of_joint[j] for j in range(model.njnt) if model.jnt_bodyid[j] == b and j in dof_of_joint]
            js.sort(key=lambda k: jid[k])
            body_joints.append(tuple(js))
        return Tree._assemble(
            parent, body_joints,
            body_R0=quat_to_matrix(model.body_quat[bodies]),
            body_p0=np.array(model.body_pos[bodies]),
            body_com=np.array(model.body_ipos[bodies]),
            body_mass=np.array(model.body_mass[bodies]),
            body_names=tuple(model.body(b).name for b in bodies),
            joint_axis=np.array([model.jnt_axis[j] for j in jid]),
        )

    @staticmethod
    def from_layout(geometry):
        """The tree of a hand geometry without compiling a MuJoCo model: the bodies as the MJCF
        writes them (:func:`..hand.mjcf.body_layout`), masses and centres of mass by MuJoCo's
        rules for its geoms (a capsule's mass is density x (pi r^2 L + 4/3 pi r^3), at its
        middle; a box's density x its volume, at its centre).  Equal to :meth:`from_model` of
        the compiled fixed-forearm model to rounding (a test checks it); a kinematic bake
        right after opening a file needs the tree and no compiled model (3-4 ms saved)."""
        from ..hand.mjcf import body_layout, joint_axes

        layout = body_layout(geometry)
        density = geometry.density
        dof = {n: k for k, n in enumerate(DOF_NAMES)}
        B = len(layout)
        com, mass = np.zeros((B, 3)), np.zeros(B)
        quats = np.array([b.quat if b.quat is not None else (1.0, 0.0, 0.0, 0.0) for b in layout])
        quats /= np.linalg.norm(quats, axis=1, keepdims=True)  # as MuJoCo normalises them
        for i, b in enumerate(layout):
            if b.geom is None:
                continue
            kind, *size = b.geom
            if kind == "capsule":
                length, r = size
                mass[i] = density * (np.pi * r * r * length + 4.0 / 3.0 * np.pi * r ** 3)
                com[i] = (0.5 * length, 0.0, 0.0)
            else:
                centre, half = size
                mass[i] = density * 8.0 * half[0] * half[1] * half[2]
                com[i] = centre
        axes = joint_axes(geometry.side)
        return Tree._assemble(
            np.array([b.parent for b in layout]), [tuple(dof[n] for n in b.joints) for b in layout],
            body_R0=quat_to_matrix(quats),
            body_p0=np.array([b.pos for b in layout], dtype=float),
            body_com=com,
            body_mass=mass,
            body_names=tuple(b.name for b in layout),
            joint_axis=np.array([axes[n] for n in DOF_NAMES], dtype=float),
        )

    @staticmethod
    def _assemble(parent, body_joints, **arrays):
        """A Tree from its bodies' parents and joints (DOF indices in application order) and
        its arrays, with the ancestry worked out (following bodies and the joint order
        inside each body)."""
        B = len(parent)
        chain = {}
        for i in range(B):
            up = list(chain[parent[i]]) if parent[i] >= 0 else []
            chain[i] = up
            for k in body_joints[i]:
                chain[i] = chain[i] + [k]
        ancestor = np.zeros((N_DOF, N_DOF), dtype=bool)
        subtree = np.zeros((N_DOF, B), dtype=bool)
        for i in range(B):
            up = chain[parent[i]] if parent[i] >= 0 else []
            for pos, k in enumerate(body_joints[i]):
                ancestor[k, up + list(body_joints[i][: pos + 1])] = True
            for k in chain[i]:
                subtree[k, i] = True
        return Tree(parent=parent, body_joints=tuple(body_joints), ancestor=ancestor, subtree=subtree, **arrays)

    def forward(self, q, with_frames=False):
        """World joint axes (N,23,3), anchors (N,23,3) and body COMs (N,B,3) for q (N,23)."""
        axes, anchors, com, Rb, pb = self._kinematics(q)
        back = self._plan["back"]
        if with_frames:
            return axes, anchors, com[:, back], Rb[:, back], pb[:, back]
        return axes, anchors, com[:, back]

    def _kinematics(self, q):
        """:meth:`forward` with the bodies left depth by depth (see :meth:`_plan`):
        (axes, anchors, COMs, rotations, origins)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        N = q.shape[0]
        plan = self._plan
        # Every joint column's rotation at once by Rodrigues, I + sin K + (1 - cos) K^2
        # written as (R0 + R0 K^2) + sin R0 K - cos R0 K^2: the first joint of a body
        # carries the body's rest frame (and, below a body that never moves, that
        # body's frame too), so neither costs a product of its own.  Columns are
        # laid out depth by depth and slot by slot (padding of shorter bodies is a
        # constant column), so every product below works on contiguous slices.
        a, b, c = plan["basis"]
        qc = q[:, plan["column_dof"]]
        local = np.multiply(np.sin(qc)[:, :, None], b)
        local -= np.cos(qc)[:, :, None] * c
        local += a
        local = local.reshape(N, len(a), 3, 3)
        R_fixed, p_fixed, com_fixed = plan["fixed"]
        B = len(self.parent)
        F = len(R_fixed)  # bodies that never move come first
        Rb = np.empty((N, B, 3, 3))  # bodies depth by depth (plan["back"] restores MuJoCo's order)
        pb = np.empty((N, B, 3))
        Rb[:, :F] = R_fixed
        pb[:, :F] = p_fixed
        after = np.empty((N, len(a), 3, 3))  # each column's frame once it has turned
        # Joints apply on the right, in order: MuJoCo's body frame, then each joint.
        for bodies, parents, blocks, p0 in plan["levels"]:
            if parents is None:  # below fixed bodies: their frames are in the basis
                R = local[:, blocks[0]]
                pos = p0  # broadcast on assignment
            else:
                Rp = Rb[:, parents]
                R = np.matmul(Rp, local[:, blocks[0]])
                pos = pb[:, parents] + Rp[..., 0] * p0[:, 0, None] + Rp[..., 1] * p0[:, 1, None] + Rp[..., 2] * p0[:, 2, None]
            after[:, blocks[0]] = R
            for block in blocks[1:]:
                R = np.matmul(R, local[:, block])
                after[:, block] = R
            Rb[:, bodies] = R
            pb[:, bodies] = pos
        # A joint's own turn leaves its axis be, so the frame after it gives the axis;
        # for axes along a coordinate axis of the body that is one column of it.
        if plan["axis_entries"] is not None:
            rows, sign = plan["axis_entries"]
            axes = after.reshape(N, len(a), 9)[:, plan["joint_column"][:, None], rows] * sign
        else:
            axes = np.matmul(after[:, plan["joint_column"]], self.joint_axis[:, :, None])[..., 0]
        cm = plan["com"]
        com = np.empty((N, B, 3))
        com[:, :F] = com_fixed
        Rm, pm = Rb[:, F:], pb[:, F:]
        np.add(pm, Rm[..., 0] * cm[:, 0, None], out=com[:, F:])
        com[:, F:] += Rm[..., 1] * cm[:, 1, None]
        com[:, F:] += Rm[..., 2] * cm[:, 2, None]
        anchors = pb[:, plan["joint_body"]]  # joints sit at their body's origin
        return axes, anchors, com, Rb, pb

    @property
    def _plan(self):
        """Constants of :meth:`_kinematics` (see there): the bodies depth by depth
        (those that never move first), the Rodrigues basis of every joint
        column and, per depth, (slice of its bodies, its parents' slice or
        indices or None below fixed bodies, its slots' column slices, the
        bodies' offsets in their parents)."""
        cached = self.__dict__.get("_fw")
        if cached is not None:
            return cached
        B = len(self.parent)
        depth = np.zeros(B, dtype=int)
        for i, p in enumerate(self.parent):
            depth[i] = 0 if p < 0 else depth[p] + 1  # parents precede children (MuJoCo order)
        # Bodies that never move: jointless, under fixed bodies or the world.
        fixed = np.zeros(B, dtype=bool)
        for i, p in enumerate(self.parent):
            fixed[i] = not self.body_joints[i] and (p < 0 or fixed[p])
        R_world = np.zeros((B, 3, 3))
        p_world = np.zeros((B, 3))
        for i, p in enumerate(self.parent):
            if fixed[i]:
                Rp, pp = (np.eye(3), np.zeros(3)) if p < 0 else (R_world[p], p_world[p])
                R_world[i] = Rp @ self.body_R0[i]
                p_world[i] = pp + Rp @ self.body_p0[i]
        by_depth = [list(np.nonzero((depth == d) & ~fixed)[0]) for d in range(depth.max() + 1)]
        by_depth = [level for level in by_depth if level]
        fixed_bodies = list(np.nonzero(fixed)[0])
        order = fixed_bodies + [b for level in by_depth for b in level]
        where = {b: i for i, b in enumerate(order)}
        c0, c1, c2, column_dof = [], [], [], []
        joint_column = np.zeros(N_DOF, dtype=np.intp)

        def column(R, K=None, dof=None):
            K = np.zeros((3, 3)) if K is None else K
            c0.append((R + R @ K @ K).ravel()); c1.append((R @ K).ravel()); c2.append((R @ K @ K).ravel())
            column_dof.append(0 if dof is None else dof)
            if dof is not None:
                joint_column[dof] = len(c0) - 1

        def cross_matrix(x, y, z):
            return np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]], dtype=float)

        levels = []
        for level in by_depth:
            width = max(1, max(len(self.body_joints[b]) for b in level))
            under_fixed = all(self.parent[b] < 0 or fixed[self.parent[b]] for b in level)
            blocks = []
            for slot in range(width):
                first = len(c0)
                for b in level:
                    js = self.body_joints[b]
                    if slot == 0:
                        R = self.body_R0[b]
                        if under_fixed and self.parent[b] >= 0:
                            R = R_world[self.parent[b]] @ R
                    else:
                        R = np.eye(3)
                    if slot < len(js):
                        column(R, cross_matrix(*self.joint_axis[js[slot]]), js[slot])
                    else:
                        column(R)  # a jointless body's rest frame, or padding
                blocks.append(slice(first, len(c0)))
            here = slice(where[level[0]], where[level[0]] + len(level))
            if under_fixed:
                parents = None
                p0 = np.array([self.body_p0[b] if self.parent[b] < 0 else
                               p_world[self.parent[b]] + R_world[self.parent[b]] @ self.body_p0[b] for b in level])
            else:
                up = [where[self.parent[b]] for b in level]
                if len(set(up)) == 1:
                    parents = slice(up[0], up[0] + 1)  # one parent for all: broadcast
                elif up == list(range(up[0], up[0] + len(up))):
                    parents = slice(up[0], up[0] + len(up))
                else:
                    parents = np.array(up, dtype=np.intp)
                p0 = np.array(self.body_p0[level])
            levels.append((here, parents, blocks, p0))
        axis = np.asarray(self.joint_axis, dtype=float)
        unit = np.all((np.abs(axis) == 1.0).sum(axis=1) == 1) and np.all((axis == 0.0).sum(axis=1) == 2)
        axis_entries = None
        if unit:
            col = np.argmax(np.abs(axis), axis=1)
            sign = axis[np.arange(N_DOF), col][:, None]
            axis_entries = (np.arange(3)[None, :] * 3 + col[:, None], sign)  # entries (row, col) of each frame
        joint_body = np.zeros(N_DOF, dtype=np.intp)
        for b, js in enumerate(self.body_joints):
            joint_body[list(js)] = where[b]
        com_fixed = np.array([p_world[b] + R_world[b] @ self.body_com[b] for b in fixed_bodies]).reshape(-1, 3)
        mass = self.body_mass[order]
        moved = self.subtree[:, order].astype(float)
        cached = {
            "basis": (np.array(c0), np.array(c1), np.array(c2)),
            "column_dof": np.array(column_dof, dtype=np.intp),
            "joint_column": joint_column,
            "levels": tuple(levels),
            "axis_entries": axis_entries,
            "joint_body": joint_body,
            "fixed": (R_world[fixed_bodies].reshape(-1, 3, 3), p_world[fixed_bodies].reshape(-1, 3), com_fixed),
            "com": np.array(self.body_com[order[len(fixed_bodies):]]),
            "back": np.array([where[b] for b in range(B)], dtype=np.intp),
            # Depth-ordered constants of the statics: mass moved by each joint, per body.
            "mass": mass,
            "moved_mass": moved * mass[None, :],
            "mass_moved": moved @ mass,
        }
        object.__setattr__(self, "_fw", cached)
        return cached

    def body_frames(self, q):
        """(rotations (N,B,3,3), origins (N,B,3)) of every body in the forearm frame."""
        _, _, _, R, p = self.forward(q, with_frames=True)
        return R, p

    def angles_of(self, rotations: np.ndarray, known: np.ndarray, fallback: np.ndarray,
                  iterations: int = 12) -> np.ndarray:
        """DOF angles (N,23) that put the bodies at ``rotations`` (N,B,3,3), forearm frame: the
        inverse of :meth:`body_frames`' rotations.  ``known`` (B,) bool: the bodies whose
        rotations are given (a body without joints sits where its parent puts it); the others,
        their descendants, and the DOFs no known body pins take ``fallback`` (23,).  Each body's
        joints are fitted to its rotation relative to its parent's: one hinge (nearest in the
        Frobenius norm) and two or three perpendicular ones in closed form, others by
        Gauss-Newton on the rotation's log (a rotation no hinge set reaches exactly, a twist the
        joint has not, is met as nearly as the hinges allow)."""
        R = np.asarray(rotations, dtype=float)
        N = R.shape[0]
        q = np.broadcast_to(np.asarray(fallback, dtype=float), (N, N_DOF)).copy()
        world = np.empty_like(R)
        placed = np.zeros(len(self.parent), dtype=bool)
        fit = []
        for b, p in enumerate(self.parent):
            if p >= 0 and not placed[p]:
                continue
            if known[b]:
                world[:, b] = R[:, b]
                placed[b] = True
                if self.body_joints[b]:
                    fit.append(b)
            elif not self.body_joints[b]:  # a body no joint turns (the forearm): where it sits
                world[:, b] = self.body_R0[b] if p < 0 else world[:, p] @ self.body_R0[b]
                placed[b] = True
        if not fit:
            return q
        fit = np.array(fit)
        parents = self.parent[fit]
        parent_R = np.where((parents >= 0)[None, :, None, None], world[:, np.maximum(parents, 0)], np.eye(3))
        # Each body's joints' product Rot(q1, a1) Rot(q2, a2) ... = R0^T parent^T R, all at once.
        local = np.swapaxes(self.body_R0[fit], -1, -2)[None] @ np.swapaxes(parent_R, -1, -2) @ world[:, fit]
        by_count = {}
        for k, b in enumerate(fit):
            by_count.setdefault(len(self.body_joints[b]), []).append(k)
        for count, ks in by_count.items():
            joints = np.array([self.body_joints[fit[k]] for k in ks])  # (K, count)
            axes = self.joint_axis[joints]  # (K, count, 3)
            q[:, joints.ravel()] = _hinge_angles(local[:, ks], axes, iterations).reshape(N, -1)
        return q

    def _levers(self, q):
        """(axes, COMs depth by depth, u (N,23,3)) for q: gravity's torque on joint j is u_j . G,
        with u_j = a_j x r_j and r_j = sum over the bodies j moves of m_b (c_b - p_j)."""
        axes, anchors, com = self._kinematics(q)[:3]
        plan = self._plan
        r = np.matmul(plan["moved_mass"], com) - plan["mass_moved"][None, :, None] * anchors
        return axes, com, _cross(axes, r)

    @functools.cached_property
    def torque_scale(self):
        """The hand's largest gravity torque (N m) at zero joint angles, over all gravity
        directions (its wrist's): the scale of every torque of this hand."""
        levers = self.torque_levers(np.zeros((1, N_DOF)))[0]
        return float(np.max(np.linalg.norm(levers, axis=-1))) * GRAVITY_M_S2

    def torque_levers(self, q):
        """u (N,23,3): joint j's gravity torque is u_j . G for any gravity vector G."""
        return self._levers(q)[2]

    def gravity_torques(self, q, gravity):
        """Joint torques of gravity (N,23) for configurations q and gravity vectors (N,3) or (3,)."""
        u = self.torque_levers(q)
        G = _rows(gravity, u.shape[0])
        return np.matmul(u, G[:, :, None])[..., 0]

    def statics(self, q, gravity, gravity_rate=None):
        """(torques (N,23), Jacobian d torque / d q (N,23,23), potential energy (N,)).

        With ``gravity_rate`` (N,3) also the torques (N,23) of that gravity vector
        from the same kinematics (torques are linear in gravity).
        """
        axes, com, u = self._levers(q)
        N = axes.shape[0]
        G = _rows(gravity, N)
        tau = np.matmul(u, G[:, :, None])[..., 0]
        w = _cross(G[:, None, :], axes)  # (a_k x u_j) . G = u_j . (G x a_k)
        T = np.matmul(u, np.swapaxes(w, 1, 2)) * self.ancestor[None]
        J = T + np.swapaxes(T, 1, 2)
        diag = np.arange(N_DOF)
        J[:, diag, diag] -= T[:, diag, diag]
        energy = -np.matmul(com, G[:, :, None])[..., 0] @ self._plan["mass"]
        if gravity_rate is None:
            return tau, J, energy
        rate = _rows(gravity_rate, N)
        return tau, J, energy, np.matmul(u, rate[:, :, None])[..., 0]

