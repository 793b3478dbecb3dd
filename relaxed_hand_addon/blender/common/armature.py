"""Blender side of the rig: bone tables from armatures, forearm orientation, writing poses.

Converts Blender data to the plain inputs of the rig layer (rig.mapping / rig.measure) and the core
and their outputs back to pose bones.  No physics here.
"""

import itertools
import math
from dataclasses import dataclass

import bpy
import numpy as np
from mathutils import Matrix, Quaternion, Vector

from ... import core
from ...core.errors import GeometryError
from ...core.rotations import matrix_to_quat
from ...rig.measure import UnitsError, measure
from ...rig.mapping import Bone, HandMapping, detect_hands


def matrices_to_array(mats):
    """(T, 3, 3) float array of T mathutils 3x3 matrices.  numpy.array asks every
    matrix and row for its items one call at a time (about 8x slower for a bake)."""
    flat = itertools.chain.from_iterable(itertools.chain.from_iterable(mats))
    return np.fromiter(flat, dtype=float, count=9 * len(mats)).reshape(len(mats), 3, 3)


def vectors_to_array(vecs):
    """(T, 3) float array of T mathutils 3-vectors."""
    return np.fromiter(itertools.chain.from_iterable(vecs), dtype=float, count=3 * len(vecs)).reshape(len(vecs), 3)


def armature_scale(obj):
    """Metres per armature unit (object scale x scene unit scale); refuses non-uniform scale."""
    sx, sy, sz = obj.matrix_world.to_scale()
    values = [abs(sx), abs(sy), abs(sz)]
    if not all(math.isfinite(v) for v in values) or min(values) < 1e-9:
        raise GeometryError(f"The armature {obj.name!r} has a zero or non-finite scale.")
    if max(values) / min(values) > 1.0 + 1e-4:
        raise GeometryError(
            f"The armature {obj.name!r} has a non-uniform scale ({sx:.3g}, {sy:.3g}, {sz:.3g}); "
            "apply the scale (Ctrl+A) first."
        )
    unit = bpy.context.scene.unit_settings.scale_length if bpy.context.scene else 1.0
    return values[0] * (unit if unit > 0 else 1.0)


def bone_table(obj):
    """{name: Bone} of an armature's rest bones in armature space."""
    if obj is None or obj.type != "ARMATURE":
        kind = "nothing" if obj is None else f"a {obj.type.lower()}"
        raise GeometryError(f"Relaxed Hand needs an armature, but the active object is {kind}.")
    out = {}
    for b in obj.data.bones:
        head, tail = tuple(b.head_local), tuple(b.tail_local)
        if not all(math.isfinite(v) for v in head + tail):
            raise GeometryError(f"The bone {b.name!r} has a non-finite rest position.")
        out[b.name] = Bone(b.name, b.parent.name if b.parent else "", head, tail)
    return out


def find_hands(obj):
    """Detected HandMappings of an armature (names, then topology)."""
    return detect_hands(bone_table(obj))


def measure_hand(obj, mapping):
    """RigHand of one mapping of this armature."""
    try:
        return measure(bone_table(obj), mapping, armature_scale(obj))
    except UnitsError as exc:
        raise GeometryError(
            f"{exc} Re-import it with Scale {1 / exc.factor:g} (the BVH and FBX importers' Scale option), "
            f"or scale the armature {obj.name!r} by {1 / exc.factor:g} and apply it (Ctrl+A > Scale), "
            "then detect and build again."
        ) from None


def rotation_part(m):
    """Rotation part of a 4x4 or 3x3 matrix, scale removed."""
    m3 = m.to_3x3() if len(m) == 4 else m.copy()
    return m3.normalized()


def _proper_frame(m3):
    return all(math.isfinite(v) for row in m3 for v in row) and abs(m3.determinant()) > 1e-12


def _np3(m):
    return np.array([[m[i][j] for j in range(3)] for i in range(3)])


def _mat3(a):
    return Matrix([[float(a[i, j]) for j in range(3)] for i in range(3)])


def forearm_world_frame(obj_eval, rig_hand):
    """(3,3) forearm frame (distal, lateral, dorsal) in world space, from evaluated data."""
    name = rig_hand.mapping.forearm
    posed = obj_eval.pose.bones[name].matrix.to_3x3()
    world = obj_eval.matrix_world.to_3x3()
    # mathutils "normalizes" a NaN matrix to zeros, so check before: a finite, invertible frame.
    if not _proper_frame(posed):
        raise GeometryError(f"The forearm bone {name!r} has a non-finite pose.")
    if not _proper_frame(world):
        raise GeometryError(f"The armature {obj_eval.name!r} has a non-finite pose.")
    rest = obj_eval.data.bones[name].matrix_local
    R_posed = _np3(posed.normalized()) @ _np3(rotation_part(rest)).T  # rest -> posed, armature space
    world = _np3(world.normalized())
    return world @ R_posed @ rig_hand.forearm_frame, R_posed


def forearm_orientation(obj_eval, rig_hand):
    """(inclination, rotation) of the forearm from evaluated data."""
    F, _ = forearm_world_frame(obj_eval, rig_hand)
    if not np.all(np.isfinite(F)):
        raise GeometryError(f"The forearm bone {rig_hand.mapping.forearm!r} has a non-finite pose.")
    return core.orientation(F)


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
        self.F = _mat3(rig_hand.forearm_frame)
        self.F_T = self.F.transposed()
        self._body_R0 = [_mat3(r) for r in tree.body_R0]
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
        if not (_proper_frame(posed) and _proper_frame(world)):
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
        rest_F = _np3(self.rest_T[self.forearm]) @ _np3(self.F)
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
            rest = {n: _np3(self.rest[n]) for n in names}
            F = _np3(self.F)
            R_rest_T = [_np3(r) for r in self.R_rest_T]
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


def _under_any(bone, names):
    p = bone.parent
    while p is not None:
        if p.name in names:
            return True
        p = p.parent
    return False


def get_basis(pb):
    """A pose bone's local rotation as a Quaternion, whatever its rotation mode."""
    if pb.rotation_mode == "QUATERNION":
        return pb.rotation_quaternion.copy()
    if pb.rotation_mode == "AXIS_ANGLE":
        w = pb.rotation_axis_angle
        return Quaternion((w[1], w[2], w[3]), w[0])
    return pb.rotation_euler.to_quaternion()


def rotation_channels(pb):
    """(property name, channel count) of a pose bone's rotation in its rotation mode."""
    mode = pb.rotation_mode
    if mode == "QUATERNION":
        return "rotation_quaternion", 4
    if mode == "AXIS_ANGLE":
        return "rotation_axis_angle", 4
    return "rotation_euler", 3


def set_basis(pb, quat):
    """Write a Quaternion into a pose bone in its own rotation mode."""
    prop, values = _basis_values(pb, quat)
    setattr(pb, prop, values)


def _continuous(quat, current):
    """``quat`` (w, x, y, z) as a tuple, its sign flipped where that keeps it on the side of the
    ``current`` quaternion's (what is there), so nothing interpolates the long way round."""
    w, x, y, z = quat
    a, b, c, d = current
    if w * a + x * b + y * c + z * d < 0.0:
        return -w, -x, -y, -z
    return w, x, y, z


def _basis_values(pb, quat):
    """(property name, values) that put Quaternion ``quat`` into a pose bone in its rotation mode."""
    mode = pb.rotation_mode
    if mode == "QUATERNION":
        return "rotation_quaternion", _continuous(quat, pb.rotation_quaternion)
    if mode == "AXIS_ANGLE":
        axis, angle = quat.to_axis_angle()
        return "rotation_axis_angle", (angle, axis[0], axis[1], axis[2])
    return "rotation_euler", tuple(quat.to_euler(mode, pb.rotation_euler))


def write_bases(obj, bases):
    """Write {bone: Quaternion} local rotations into ``obj``'s pose bones (as :func:`set_basis`
    does each) and tag the armature once.

    Setting a pose bone's rotation through RNA tags the object and queues a
    notifier at every write; the live handler writes a whole hand each frame,
    so it sets the raw arrays and tags the object once.
    Any tag of the original copies it into the evaluated object, which then
    re-evaluates whole (its pose, and what depends on it: deformed meshes,
    other objects' constraints and drivers).  RNA's own pose update tags
    geometry too, which costs more for the same evaluated result, so the
    object's transform is tagged instead (a test reads the same frame's
    evaluated pose and deformed mesh; docs/performance.md has the figures).
    """
    bones = obj.pose.bones
    for name, quat in bases.items():
        _, raw, values = _raw_values(bones[name], quat)
        raw.foreach_set(values)
    if bases:
        obj.update_tag(refresh={"OBJECT"})


def _raw_values(pb, quat):
    """(property, its raw array, values) that put ``quat`` (a Quaternion or (w, x, y, z)) into
    pose bone ``pb`` in its rotation mode.  A quaternion bone's raw array is read and written in
    place (no mathutils wrapper per bone: half the cost of a hand's write), the sign kept
    continuous with what is there."""
    if pb.rotation_mode == "QUATERNION":
        raw = pb.path_resolve("rotation_quaternion", False)
        w, x, y, z = quat
        a, b, c, d = raw[:]
        return "rotation_quaternion", raw, (-w, -x, -y, -z) if w * a + x * b + y * c + z * d < 0.0 else (w, x, y, z)
    prop, values = _basis_values(pb, quat if isinstance(quat, Quaternion) else Quaternion(quat))
    return prop, pb.path_resolve(prop, False), values


def write_prepared(obj, obj_eval, bases):
    """Write {bone: (w, x, y, z)} local rotations into ``obj``'s pose bones and into the same
    bones of its evaluated copy ``obj_eval``, tagging nothing: before a frame is evaluated, the
    evaluated armature is then posed with them without being copied again from the original
    (see :mod:`..live.prepared_poses`), and a later copy (an edit tags the rig) copies the same values.
    Bone by bone, as :func:`write_bases`: a collection's ``foreach_set`` over every bone
    would be fewer calls, but it updates the armature as RNA does (measured: a copy and a second
    evaluation of the frame).  Returns {bone: (property, values as the evaluated bone holds
    them)}, for :func:`held_prepared`."""
    bones, eval_bones = obj.pose.bones, obj_eval.pose.bones
    held = {}
    for name, quat in bases.items():
        prop, raw, values = _raw_values(bones[name], quat)
        raw.foreach_set(values)
        target = eval_bones[name].path_resolve(prop, False)
        target.foreach_set(values)
        held[name] = (prop, target[:])
    return held


def held_prepared(obj_eval, held):
    """Whether the evaluated bones hold exactly what :func:`write_prepared` wrote (a keyed
    bone's F-curve, or a copy from an original something else changed, shows here)."""
    eval_bones = obj_eval.pose.bones
    return all(getattr(eval_bones[name], prop)[:] == values for name, (prop, values) in held.items())


def bone_angles(obj_eval, rig_hand):
    """Anatomical angles (23,) measured from the evaluated pose, as tests and reports see them.

    Re-measures the posed bones with the same rules as the rest pose: the
    result is what an animator would read off the posed rig.
    """
    from ...rig.measure import measure as measure_rest

    table = {}
    for pb in obj_eval.pose.bones:
        table[pb.name] = Bone(pb.name, pb.parent.name if pb.parent else "", tuple(pb.head), tuple(pb.tail))
    posed = measure_rest(table, rig_hand.mapping, rig_hand.scale)
    return posed.rest_angles


__all__ = [
    "HandMapping",
    "armature_scale",
    "bone_angles",
    "bone_table",
    "find_hands",
    "forearm_orientation",
    "get_basis",
    "measure_hand",
    "rotation_channels",
    "set_basis",
    "write_bases",
]
