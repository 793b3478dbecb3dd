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

from dataclasses import dataclass

import numpy as np

from .dofs import DOF_NAMES, N_DOF
from .rotations import quat_to_matrix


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
        B = len(bodies)
        # Ancestry, following bodies and the joint order inside each body.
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
        return Tree(
            parent=parent,
            body_R0=quat_to_matrix(model.body_quat[bodies]),
            body_p0=np.array(model.body_pos[bodies]),
            body_com=np.array(model.body_ipos[bodies]),
            body_mass=np.array(model.body_mass[bodies]),
            body_joints=tuple(body_joints),
            body_names=tuple(model.body(b).name for b in bodies),
            joint_axis=np.array([model.jnt_axis[j] for j in jid]),
            ancestor=ancestor,
            subtree=subtree,
        )

    def forward(self, q, with_frames=False):
        """World joint axes (N,23,3), anchors (N,23,3) and body COMs (N,B,3) for q (N,23)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        N = q.shape[0]
        B = len(self.parent)
        basis = self._axis_matrices
        # Rodrigues about each joint's fixed local axis, all joints at once, as one
        # product with [1, sin, 1 - cos]; an identity "joint" (index N_DOF) pads
        # bodies with fewer joints.
        coef = np.ones((N, N_DOF + 1, 1, 3))
        coef[:, :N_DOF, 0, 1] = np.sin(q)
        coef[:, :N_DOF, 0, 2] = 1.0 - np.cos(q)
        coef[:, N_DOF, 0, 1:] = 0.0
        local = np.matmul(coef, basis).reshape(N, N_DOF + 1, 3, 3)
        Rb = np.empty((N, B, 3, 3))
        pb = np.empty((N, B, 3))
        frame_before = np.empty((N, N_DOF + 1, 3, 3))
        anchors = np.empty((N, N_DOF + 1, 3))
        # One depth of the tree at a time (a handful of batched products instead
        # of a Python loop over bodies: this runs thousands of times per build).
        # Joints apply on the right, in order: MuJoCo's body frame, then each joint.
        for bodies, parents, slots in self._levels:
            if parents is None:
                R = np.broadcast_to(self.body_R0[bodies], (N, len(bodies), 3, 3))
                pos = np.broadcast_to(self.body_p0[bodies], (N, len(bodies), 3))
            else:
                Rp = Rb[:, parents]
                R = np.matmul(Rp, self.body_R0[bodies])
                pos = pb[:, parents] + np.matmul(Rp, self.body_p0[bodies][:, :, None])[..., 0]
            for ks in slots:
                frame_before[:, ks] = R
                anchors[:, ks] = pos
                R = np.matmul(R, local[:, ks])
            Rb[:, bodies] = R
            pb[:, bodies] = pos
        # matmul, not einsum: several times faster for these small stacked products.
        axes = np.matmul(frame_before[:, :N_DOF], self.joint_axis[:, :, None])[..., 0]
        com = pb + np.matmul(Rb, self.body_com[:, :, None])[..., 0]
        anchors = anchors[:, :N_DOF]
        if with_frames:
            return axes, anchors, com, Rb, pb
        return axes, anchors, com

    @property
    def _levels(self):
        """Per depth: (bodies, their parents or None at the root, joint slots padded with N_DOF)."""
        cached = self.__dict__.get("_lv")
        if cached is None:
            depth = np.zeros(len(self.parent), dtype=int)
            for i, p in enumerate(self.parent):
                depth[i] = 0 if p < 0 else depth[p] + 1  # parents precede children (MuJoCo order)
            cached = []
            for d in range(depth.max() + 1):
                bodies = np.nonzero(depth == d)[0]
                width = max(len(self.body_joints[b]) for b in bodies)
                slots = np.full((width, len(bodies)), N_DOF, dtype=np.intp)
                for n, b in enumerate(bodies):
                    slots[:len(self.body_joints[b]), n] = self.body_joints[b]
                cached.append((bodies, None if d == 0 else self.parent[bodies], [s for s in slots]))
            cached = tuple(cached)
            object.__setattr__(self, "_lv", cached)
        return cached

    def body_frames(self, q):
        """(rotations (N,B,3,3), origins (N,B,3)) of every body in the forearm frame."""
        _, _, _, R, p = self.forward(q, with_frames=True)
        return R, p

    @property
    def _axis_matrices(self):
        """(N_DOF + 1, 3, 9): per joint the flattened [I, K, K^2] of its axis (identity last)."""
        cached = self.__dict__.get("_K")
        if cached is None:
            cached = np.zeros((N_DOF + 1, 3, 9))
            cached[:, 0] = np.eye(3).ravel()
            for k, (x, y, z) in enumerate(self.joint_axis):
                K = np.array([[0, -z, y], [z, 0, -x], [-y, x, 0]])
                cached[k, 1] = K.ravel()
                cached[k, 2] = (K @ K).ravel()
            object.__setattr__(self, "_K", cached)
        return cached

    def _moments(self, anchors, com):
        # r_j = sum over moved bodies of m_b (c_b - p_j)
        weighted = com * self.body_mass[None, :, None]
        mass_moved = self.subtree @ self.body_mass  # (23,)
        return np.matmul(self.subtree.astype(float), weighted) - mass_moved[None, :, None] * anchors

    def gravity_torques(self, q, gravity):
        """Joint torques of gravity (N,23) for configurations q and gravity vectors (N,3) or (3,)."""
        axes, anchors, com = self.forward(q)
        G = np.broadcast_to(np.asarray(gravity, dtype=float), (axes.shape[0], 3))
        u = np.cross(axes, self._moments(anchors, com))
        return np.matmul(u, G[:, :, None])[..., 0]

    def statics(self, q, gravity, gravity_rate=None):
        """(torques (N,23), Jacobian d torque / d q (N,23,23), potential energy (N,)).

        With ``gravity_rate`` (N,3) also the torques (N,23) of that gravity vector
        from the same kinematics (torques are linear in gravity).
        """
        axes, anchors, com = self.forward(q)
        N = axes.shape[0]
        G = np.broadcast_to(np.asarray(gravity, dtype=float), (N, 3))
        u = np.cross(axes, self._moments(anchors, com))
        tau = np.matmul(u, G[:, :, None])[..., 0]
        w = np.cross(G[:, None, :], axes)  # (a_k x u_j) . G = u_j . (G x a_k)
        T = np.matmul(u, np.swapaxes(w, 1, 2)) * self.ancestor[None]
        J = T + np.swapaxes(T, 1, 2)
        diag = np.arange(N_DOF)
        J[:, diag, diag] -= T[:, diag, diag]
        energy = -np.matmul(com, G[:, :, None])[..., 0] @ self.body_mass
        if gravity_rate is None:
            return tau, J, energy
        rate = np.broadcast_to(np.asarray(gravity_rate, dtype=float), (N, 3))
        return tau, J, energy, np.matmul(u, rate[:, :, None])[..., 0]

