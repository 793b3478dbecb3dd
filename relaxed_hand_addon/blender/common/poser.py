"""The hand's poser: DOF angles to the mapped bones' local rotations, one frame (mathutils) or
many at once (numpy), from what a frame's evaluated rig holds."""

import math
from dataclasses import dataclass

import numpy as np
from mathutils import Matrix, Vector

from .armature import forearm_world_frame, mat3, matrices_to_array, np3, proper_frame, rotation_part
from ...core.errors import GeometryError
from ...core.rotations import matrix_to_quat


@dataclass(frozen=True)
class StackedCapture:
    """What :meth:`HandPoser.capture` gives, for T frames at once as numpy: {bone: (T,3,3)}
    evaluated rotations and bases (a bake that read the bones straight from the F-curves)."""

    evaluated: dict  # bone -> (T,3,3) armature-space rotation of the evaluated pose
    basis: dict  # bone -> (T,3,3) rotation of the pose basis (the bone's own channels)
    frames: int

    def __len__(self):
        return self.frames


class HandPoser:
    """What posing one hand needs, read once from the rig's rest data.

    Per frame only the forearm's posed rotation and the model's segment
    rotations change.  The segment rotations are the core tree's forward
    kinematics redone here with mathutils (C) matrices: the same numbers as
    ``Tree.body_frames`` (a test checks it), at a fraction of numpy's
    per-call cost for a single pose.
    """

    def __init__(self, obj, rig_hand, tree):
        from ...rig.measure import BODIES

        bones = obj.data.bones
        m = rig_hand.mapping
        index = {n: i for i, n in enumerate(tree.body_names)}
        pairs = [(m.hand, "palm")]
        for digit, bodies in BODIES.items():
            pairs += list(zip(m.digits.get(digit, ()), bodies))
        self.mapped = [(name, index[body]) for name, body in pairs]
        self.rest = {b.name: rotation_part(b.matrix_local) for b in bones}
        self.rest_T = {n: r.transposed() for n, r in self.rest.items()}
        self.parent = {b.name: (b.parent.name if b.parent else None) for b in bones}
        mapped_names = {name for name, _ in self.mapped}
        self.under_mapped = {b.name: _under_any(b, mapped_names) for b in bones}
        self.hand_ancestors = set()
        p = bones[m.hand].parent
        while p is not None:
            self.hand_ancestors.add(p.name)
            p = p.parent
        self.hand = m.hand
        self.forearm = m.forearm
        self.rig_hand = rig_hand
        self.F = mat3(rig_hand.forearm_frame)
        self.F_T = self.F.transposed()
        self._body_R0 = [mat3(r) for r in tree.body_R0]
        self._parent = [int(p) for p in tree.parent]
        self._joints = [tuple((k, Vector(tree.joint_axis[k])) for k in js) for js in tree.body_joints]
        self.tree = tree
        self.R_rest_T = [r.transposed() for r in self.segment_rotations(rig_hand.rest_angles)]
        self._from_rest = [(name, k, self.R_rest_T[k] @ self.F_T @ self.rest[name]) for name, k in self.mapped]
        # Which evaluated rotations and which local bases a pose needs (see bases()).
        self.need_eval, self.need_basis = {self.forearm, self.hand}, set()
        for name in mapped_names:
            p = self.parent[name]
            while p is not None and p not in mapped_names:
                if self.under_mapped[p]:
                    self.need_basis.add(p)
                    p = self.parent[p]
                else:
                    self.need_eval.add(p)
                    break

    def segment_rotations(self, q):
        """Rotation of every model body in the forearm frame (list of 3x3 Matrix)."""
        out = []
        for i, p in enumerate(self._parent):
            R = self._body_R0[i] if p < 0 else out[p] @ self._body_R0[i]
            for k, axis in self._joints[i]:
                R = R @ Matrix.Rotation(float(q[k]), 3, axis)
            out.append(R)
        return out

    def forearm_frame(self, obj_eval):
        """:func:`forearm_world_frame` in mathutils (single precision, a fraction of the cost:
        the live handler and the bakes' scene reading call it every frame)."""
        posed = obj_eval.pose.bones[self.forearm].matrix.to_3x3()
        world = obj_eval.matrix_world.to_3x3()
        if not (proper_frame(posed) and proper_frame(world)):
            forearm_world_frame(obj_eval, self.rig_hand)  # raises the error that names the culprit
        return world.normalized() @ posed.normalized() @ self.rest_T[self.forearm] @ self.F

    def forearm_pose(self, obj_eval, unit=1.0):
        """(wrist position (3,) in metres, forearm rotation (3,3)), world, as numpy, from evaluated
        data: what the dynamic simulation follows (``unit``: the scene's metres per unit).  The
        live preview and the bakes' sub-frames read it here, so both read the same numbers."""
        m = self.forearm_frame(obj_eval)
        # Through plain floats: numpy reads a mathutils matrix element by element, ten times slower.
        values = [*m[0], *m[1], *m[2], *(obj_eval.matrix_world @ obj_eval.pose.bones[self.hand].head)]
        if not all(map(math.isfinite, values)):
            raise GeometryError(f"The forearm bone {self.forearm!r} has a non-finite pose.")
        return np.array(values[9:]) * unit, np.array(values[:9]).reshape(3, 3)

    def orientation(self, obj_eval):
        """(inclination, rotation) of the forearm from evaluated data: core.orientation of
        :func:`forearm_world_frame`, in mathutils and plain math (a test checks they agree)."""
        up = self.forearm_frame(obj_eval)[2]  # world Z in the forearm frame: gravity as the forearm sees it
        n = up.length
        if not (math.isfinite(n) and n > 0.0):
            raise GeometryError(f"The forearm bone {self.forearm!r} has a non-finite pose.")
        return math.asin(max(-1.0, min(1.0, up[0] / n))), math.atan2(up[1] / n + 0.0, up[2] / n + 0.0)

    def direct_bones(self):
        """(bones whose pose matrices a frame's reading needs, bones whose bases it needs): what
        :meth:`from_poses` is given when the bake reads the rig without evaluating the scene."""
        return sorted(self.need_eval | {self.forearm, self.hand}), sorted(self.need_basis)

    def from_poses(self, world, poses, basis):
        """(forearm frames (T,3,3) world, wrist heads (T,3) world, :class:`StackedCapture`): what
        :meth:`forearm_frame`, the hand bone's head and :meth:`capture` give at T frames, from
        numpy pose matrices {bone: (T,4,4)}, bases likewise and the object's world matrix."""
        from ...rig.posing import column_normalized

        R, heads = self.forearm_poses(world, poses)
        ev = {n: column_normalized(poses[n][:, :3, :3]) for n in self.need_eval}
        ba = {n: column_normalized(basis[n][:, :3, :3]) for n in self.need_basis}
        return R, heads, StackedCapture(ev, ba, len(R))

    def forearm_poses(self, world, poses):
        """(forearm frames (T,3,3), wrist heads (T,3)), world, from numpy pose matrices of the
        forearm and hand bones {bone: (T,4,4)} and the object's world matrix: what
        :meth:`forearm_frame` and the hand bone's head give."""
        from ...rig.posing import column_normalized

        W = column_normalized(world[:3, :3])
        rest_F = np3(self.rest_T[self.forearm]) @ np3(self.F)
        R = W @ column_normalized(poses[self.forearm][:, :3, :3]) @ rest_F
        heads = poses[self.hand][:, :3, 3] @ world[:3, :3].T + world[:3, 3]
        return R, heads

    def capture(self, obj, obj_eval):
        """The evaluated data a pose needs at the current frame: (eval rotations, bases)."""
        ev = {n: rotation_part(obj_eval.pose.bones[n].matrix) for n in self.need_eval}
        ba = {n: obj.pose.bones[n].matrix_basis.to_3x3().normalized() for n in self.need_basis}
        return ev, ba

    def bases(self, obj, obj_eval, q):
        """{bone: Quaternion} local rotations (pose basis) that put the mapped bones at angles q."""
        return self.bases_from(self.capture(obj, obj_eval), q)

    def bases_from(self, captured, q):
        """As :meth:`bases`, from data captured at a frame (bakes replay frames this way)."""
        ev, ba = captured
        A = ev[self.forearm] @ self.rest_T[self.forearm] @ self.F
        seg = self.segment_rotations(q)
        # rest -> posed in the forearm frame, then into armature space after the forearm's pose
        desired = {name: A @ seg[k] @ C for name, k, C in self._from_rest}
        return self._local_rotations(desired, ev, ba, self.rest, self.rest_T, Matrix.transposed,
                                     Matrix.to_quaternion)

    def _local_rotations(self, desired, ev, ba, rest, rest_T, transpose, to_quat):
        """Local rotations of the mapped bones from their desired armature-space rotations.

        Shared by :meth:`bases_from` (mathutils matrices, one frame) and
        :meth:`bases_many` (numpy, stacked frames): ``rest``/``rest_T`` the bones'
        rest rotations and their transposes, ``transpose`` and ``to_quat`` in kind
        (``to_quat`` None: the local rotation matrices themselves).
        """
        hand_turn = desired[self.hand] @ transpose(ev[self.hand])
        posed = {}

        def posed_rotation(name):
            R = posed.get(name)
            if R is not None:
                return R
            R = desired.get(name)
            if R is None:
                p = self.parent[name]
                if name in ba:
                    # Below a bone we pose: carried along by it.
                    R = posed_rotation(p) @ (rest_T[p] @ rest[name]) @ ba[name]
                else:
                    R = ev[name]
                    if name not in self.hand_ancestors and name != self.forearm:
                        # A palm-like bone outside our chain that follows the hand by
                        # constraints (Rigify's ORG/DEF bones): turn it with the hand.
                        R = hand_turn @ R
            posed[name] = R
            return R

        out = {}
        for name, _ in self.mapped:
            p = self.parent[name]
            R = desired[name]
            if p is None:
                local = rest_T[name] @ R
            else:
                local = (rest_T[name] @ rest[p]) @ transpose(posed_rotation(p)) @ R
            out[name] = local if to_quat is None else to_quat(local)
        return out

    def _stacked_constants(self):
        """numpy constants of :meth:`bases_many`, made on its first call: the rest rotations of
        the bones a pose reads (not the whole armature's) and each mapped bone's rest-to-posed
        product, stacked in mapping order."""
        c = self.__dict__.get("_stacked")
        if c is None:
            names = {self.forearm, self.hand, *self.need_eval, *self.need_basis}
            for name, _ in self.mapped:
                names.add(name)
                names.add(self.parent[name])
            for name in list(self.need_basis):
                names.add(self.parent[name])
            names.discard(None)
            rest = {n: np3(self.rest[n]) for n in names}
            F = np3(self.F)
            R_rest_T = [np3(r) for r in self.R_rest_T]
            c = {
                "rest": rest,
                "rest_T": {n: r.T.copy() for n, r in rest.items()},
                "forearm": rest[self.forearm].T @ F,
                "bodies": np.array([k for _, k in self.mapped], dtype=np.intp),
                # in double precision (the mathutils products of bases_from are single)
                "from_rest": np.array([R_rest_T[k] @ F.T @ rest[name] for name, k in self.mapped]),
            }
            self._stacked = c
        return c

    def bases_many(self, captured, Q):
        """:meth:`bases_from` for many frames at once: {bone: (T, 4) quaternions (w, x, y, z)}.

        ``captured``: what :meth:`capture` returned at each of T frames (or a
        :class:`StackedCapture` of them); ``Q``:
        (T, 23) angles.  The same products as :meth:`bases_from`, stacked in
        numpy, all bones' in one product where they do not depend on each other
        (a bake of a thousand frames costs about as much as a few frames done one
        by one); the quaternions have w >= 0.
        """
        T = len(captured)
        if T == 0:
            return {name: np.zeros((0, 4)) for name, _ in self.mapped}
        if isinstance(captured, StackedCapture):
            ev, ba = captured.evaluated, captured.basis
        else:
            ev = {n: matrices_to_array([c[0][n] for c in captured]) for n in self.need_eval}
            ba = {n: matrices_to_array([c[1][n] for c in captured]) for n in self.need_basis}
        c = self._stacked_constants()
        seg = self.tree.body_frames(Q)[0]
        A = ev[self.forearm] @ c["forearm"]  # (T,3,3)
        # desired_b = A seg_k(b) C_b for every mapped bone b at once: (T, bones, 3, 3)
        stacked = np.matmul(A[:, None], np.matmul(seg[:, c["bodies"]], c["from_rest"]))
        desired = {name: stacked[:, j] for j, (name, _) in enumerate(self.mapped)}
        local = self._local_rotations(desired, ev, ba, c["rest"], c["rest_T"], lambda m: np.swapaxes(m, -1, -2), None)
        quats = matrix_to_quat(np.stack([local[name] for name, _ in self.mapped], axis=1))  # (T, bones, 4)
        return {name: quats[:, j] for j, (name, _) in enumerate(self.mapped)}


    def keyed_chains(self):
        """Per mapped bone (mapping order), (its anchor, the bones from below the anchor down to
        it): the anchor is the nearest mapped bone or the forearm above it, or the hand where its
        chain reaches neither (a finger under a palm-like bone that follows the hand by
        constraints, as Rigify's do).  What :meth:`angles_from_bases` composes."""
        c = self.__dict__.get("_keyed_chains")
        if c is None:
            anchors = {name for name, _ in self.mapped} | {self.forearm}
            c = []
            for name, _ in self.mapped:
                path, p = [name], self.parent[name]
                while p is not None and p not in anchors:
                    path.append(p)
                    p = self.parent[p]
                if p is None:  # it follows the hand: its rest relation to the hand holds
                    p, path = (self.hand if name != self.hand else self.forearm), [name]
                c.append((p, path[::-1]))
            self._keyed_chains = c
        return c

    def keyed_bones(self):
        """The bones whose bases :meth:`angles_from_bases` reads."""
        return sorted({b for _, path in self.keyed_chains() for b in path})

    def angles_from_bases(self, bases):
        """DOF angles (T,23) of the pose the local rotations ``bases`` {bone: (T,3,3)} (of
        :meth:`keyed_bones`) give the hand, relative to its forearm: what the animator's keys on
        the hand's own bones say, whatever moves the arm (constraints, IK, parents above the
        forearm take no part).  Each mapped bone is its anchor's pose composed with the rest
        relations and bases down to it (:meth:`keyed_chains`)."""
        c = self._stacked_constants()
        rest = c["rest"]
        T = len(next(iter(bases.values())))
        desired = {self.forearm: np.broadcast_to(rest[self.forearm], (T, 3, 3))}
        for (name, _), (anchor, path) in zip(self.mapped, self.keyed_chains()):
            R = desired[anchor]
            parent = anchor
            for bone in path:
                R = R @ (c["rest_T"][parent] @ rest[bone]) @ bases[bone]
                parent = bone
            desired[name] = R
        return self.angles_from_poses({n: desired[n] for n in desired})

    def angles_from_poses(self, poses):
        """DOF angles (T,23) that :meth:`bases_many` would turn into these poses: the inverse of the
        poser, from armature-space pose matrices {bone: (T,4,4)} of the forearm and every mapped
        bone (what the animator's keys put there).  Bodies whose bones are not given, and the
        DOFs only they pin, take the rig's rest angles."""
        from ...rig.posing import column_normalized

        c = self._stacked_constants()
        A = column_normalized(np.asarray(poses[self.forearm], dtype=float)[..., :3, :3]) @ c["forearm"]
        T = len(A)
        B = len(self.tree.body_names)
        seg = np.broadcast_to(np.eye(3), (T, B, 3, 3)).copy()
        known = np.zeros(B, dtype=bool)
        A_T = np.swapaxes(A, -1, -2)
        for j, (name, k) in enumerate(self.mapped):
            if name not in poses:
                continue
            R = column_normalized(np.asarray(poses[name], dtype=float)[..., :3, :3])
            seg[:, k] = A_T @ R @ c["from_rest"][j].T
            known[k] = True
        return self.tree.angles_of(seg, known, np.asarray(self.rig_hand.rest_angles, dtype=float))


def _under_any(bone, names):
    p = bone.parent
    while p is not None:
        if p.name in names:
            return True
        p = p.parent
    return False


__all__ = ["HandPoser", "StackedCapture"]
