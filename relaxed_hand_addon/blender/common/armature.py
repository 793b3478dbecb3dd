"""Reading the rig: bone tables from armatures, their scale, the measured hand, the forearm's
world frame.  Converts Blender data to the plain inputs of the rig layer (rig.mapping /
rig.measure) and the core; :mod:`.poser` turns angles into bone rotations and
:mod:`.pose_writing` writes them.  No physics here.
"""

import itertools
import math

import bpy
import numpy as np
from mathutils import Matrix

from ... import core
from ...core.errors import GeometryError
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


def proper_frame(m3):
    return all(math.isfinite(v) for row in m3 for v in row) and abs(m3.determinant()) > 1e-12


def np3(m):
    return np.array([[m[i][j] for j in range(3)] for i in range(3)])


def mat3(a):
    return Matrix([[float(a[i, j]) for j in range(3)] for i in range(3)])


def forearm_world_frame(obj_eval, rig_hand):
    """(3,3) forearm frame (distal, lateral, dorsal) in world space, from evaluated data."""
    name = rig_hand.mapping.forearm
    posed = obj_eval.pose.bones[name].matrix.to_3x3()
    world = obj_eval.matrix_world.to_3x3()
    # mathutils "normalizes" a NaN matrix to zeros, so check before: a finite, invertible frame.
    if not proper_frame(posed):
        raise GeometryError(f"The forearm bone {name!r} has a non-finite pose.")
    if not proper_frame(world):
        raise GeometryError(f"The armature {obj_eval.name!r} has a non-finite pose.")
    rest = obj_eval.data.bones[name].matrix_local
    R_posed = np3(posed.normalized()) @ np3(rotation_part(rest)).T  # rest -> posed, armature space
    world = np3(world.normalized())
    return world @ R_posed @ rig_hand.forearm_frame, R_posed


def forearm_orientation(obj_eval, rig_hand):
    """(inclination, rotation) of the forearm from evaluated data."""
    F, _ = forearm_world_frame(obj_eval, rig_hand)
    if not np.all(np.isfinite(F)):
        raise GeometryError(f"The forearm bone {rig_hand.mapping.forearm!r} has a non-finite pose.")
    return core.orientation(F)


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


__all__ = ["HandMapping", "armature_scale", "bone_angles", "bone_table", "find_hands", "forearm_orientation",
           "forearm_world_frame", "mat3", "matrices_to_array", "measure_hand", "np3", "proper_frame", "rotation_part",
           "vectors_to_array"]
