"""Body colliders: capsule objects on a character's own thighs, hips, torso, head and other arm,
parented to their bones and sized from the skinned mesh around them (the vertex groups of those
bones) or, where there is no mesh, from the bones' proportions: ordinary objects the animator
can see and adjust, as a game engine's physics asset."""

from __future__ import annotations

import re
from types import MappingProxyType

import bmesh
import bpy
import numpy as np
from mathutils import Matrix

from ...core.errors import RelaxedHandError

# Name patterns of the bones a hand rests on, per part: (part, pattern, sided).  Rigify, Mixamo,
# Unreal, MakeHuman/MPFB, VRoid, Auto-Rig Pro and BVH (HumanIK) names.
PARTS = (
    ("thigh", r"thigh|upleg|upperleg|upper_leg|leg_upper|femur|(^|[^a-z])leg0?1?$", True),
    ("hips", r"^(def-|orig-)?(hips?|pelvis)$|^spine$|^root$", False),
    ("torso", r"spine[._]?0*[2-9]$|chest|upperchest|spine1$", False),
    ("head", r"^(def-|j_bip_c_)?head$", False),
)
# Radius over length of a part's capsule where no mesh gives it: chosen to look like an adult's
# limbs on the Rigify metarig (not measured data).
RADIUS_RATIO = MappingProxyType({"thigh": 0.17, "hips": 0.55, "torso": 0.6, "head": 0.45, "upper_arm": 0.16,
                                 "forearm": 0.13})
HELPER = re.compile(r"^(mch|org|def|tweak|ik|fk|vis|ctrl)[-_.]|twist|roll|helper|_end$|\.end$", re.I)
SIDES = MappingProxyType({"left": r"(\.|_|^)l$|left|_l_|\.l\.|^l_", "right": r"(\.|_|^)r$|right|_r_|\.r\.|^r_"})


def _plain(name):
    """A bone's name in lower case without its namespace ("mixamorig:Hips" -> "hips")."""
    return name.lower().rsplit(":", 1)[-1]


def _side_of(name):
    low = _plain(name)
    if re.search(SIDES["left"], low):
        return "left"
    if re.search(SIDES["right"], low):
        return "right"
    return None


def body_bones(obj) -> list:
    """[(part, bone name)] of the armature's body parts a hand rests on: both thighs, the hips,
    the torso (its lowest spine bone above the hips) and the head, and each mapped hand's
    other arm (its upper arm and forearm)."""
    names = [b.name for b in obj.data.bones if not HELPER.search(_plain(b.name))]
    out, taken = [], set()
    for part, pattern, sided in PARTS:
        found = [n for n in names if re.search(pattern, _plain(n)) and n not in taken]
        if sided:
            for side in ("left", "right"):
                pick = [n for n in found if _side_of(n) == side]
                if pick:
                    out.append((part, pick[0]))
                    taken.add(pick[0])
        elif found:
            pick = min(found, key=lambda n: _depth(obj.data.bones[n]))
            out.append((part, pick))
            taken.add(pick)
    if not len(obj.relaxed_hand.hands):
        raise RelaxedHandError(f"The armature {obj.name!r} has no hands yet; detect them first.")
    for hand in obj.relaxed_hand.hands:
        other = next((h for h in obj.relaxed_hand.hands if h.side != hand.side), None)
        if other is None or not other.bone_forearm or other.bone_forearm not in obj.data.bones:
            continue
        forearm = obj.data.bones[other.bone_forearm]
        for part, bone in (("upper_arm", forearm.parent), ("forearm", forearm)):
            if bone is not None and bone.name not in taken:
                out.append((part, bone.name))
                taken.add(bone.name)
    return out


def _depth(bone):
    d = 0
    while bone.parent is not None:
        d, bone = d + 1, bone.parent
    return d


def _skin_radius(obj, bone):
    """The median distance of the skin around ``bone`` from its axis (m, armature space), from
    the meshes the armature deforms (vertices weighted to the bone by half or more), or None."""
    head, tail = np.array(bone.head_local), np.array(bone.tail_local)
    axis = tail - head
    length2 = float(axis @ axis)
    to_armature = np.array(obj.matrix_world.inverted())
    distances = []
    for mesh in bpy.data.objects:
        if mesh.type != "MESH" or not any(m.type == "ARMATURE" and m.object == obj for m in mesh.modifiers):
            continue
        group = mesh.vertex_groups.get(bone.name)
        if group is None:
            continue
        M = to_armature @ np.array(mesh.matrix_world)
        for v in mesh.data.vertices:
            if any(g.group == group.index and g.weight >= 0.5 for g in v.groups):
                p = M[:3, :3] @ np.array(v.co) + M[:3, 3]
                t = min(1.0, max(0.0, float((p - head) @ axis) / max(length2, 1e-12)))
                distances.append(float(np.linalg.norm(p - (head + t * axis))))
    return float(np.median(distances)) if len(distances) >= 8 else None


def _capsule_mesh(name, radius, length):
    """A capsule mesh along +Y from 0 to ``length`` (its hemispheres' centres at the ends)."""
    mesh = bpy.data.meshes.new(name)
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=16, v_segments=8, radius=radius)
    for v in bm.verts:
        v.co.y += length if v.co.y > 0 else 0.0
    bm.to_mesh(mesh)
    bm.free()
    return mesh


def add_body_colliders(obj, collection=None) -> list:
    """Capsule objects for the armature's body parts (:func:`body_bones`), parented to their
    bones, added as its colliders with the shape Capsule; returns their names.  A part that has
    one already (an object parented to the same bone and among the colliders) keeps it."""
    have = {(c.object.parent_bone if c.object.parent == obj else None) for c in obj.relaxed_hand.colliders
            if c.object is not None}
    collection = collection or bpy.context.scene.collection
    made = []
    for part, name in body_bones(obj):
        if name in have:
            continue
        bone = obj.data.bones[name]
        length = float((bone.tail_local - bone.head_local).length)
        if length <= 0.0:
            continue
        radius = _skin_radius(obj, bone) or RADIUS_RATIO[part] * length
        mesh = _capsule_mesh(f"RH {part} {name}", radius, max(length - 2 * radius, 0.0) if part != "head" else 0.0)
        col = bpy.data.objects.new(f"RH {part} {name}", mesh)
        collection.objects.link(col)
        col.display_type = "WIRE"
        col.hide_render = True
        col.parent = obj
        col.parent_type = "BONE"
        col.parent_bone = name
        # Along the bone as posed now, from its head (the parenting keeps it there as it moves).
        pb = obj.pose.bones[name]
        along = (pb.tail - pb.head).normalized()
        start = pb.head + along * (radius if part != "head" else length / 2)
        col.matrix_parent_inverse = Matrix.Identity(4)
        col.matrix_world = obj.matrix_world @ Matrix.Translation(start) @ pb.matrix.to_3x3().normalized().to_4x4()
        entry = obj.relaxed_hand.colliders.add()
        entry.object = col
        entry.shape = "CAPSULE" if part != "head" else "SPHERE"
        made.append(col.name)
    return made


__all__ = ["PARTS", "RADIUS_RATIO", "add_body_colliders", "body_bones"]
