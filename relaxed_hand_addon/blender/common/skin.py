"""The hand's collision shapes from the character's skin: the meshes the armature deforms, their
vertices weighted to the hand's bones by half or more, in the rest pose (where skin and bones were
bound), fitted by :mod:`core.contact.shapes` (a capsule radius per phalanx, the palm's breadth and
thickness).  Made once per hand and mesh state and kept in the session."""

from __future__ import annotations

from types import MappingProxyType

import bpy
import numpy as np

from ...core.contact.shapes import ContactShapes, capsule_radius, palm_half
from ...core.hand.mjcf import body_layout

# The model's bodies of each digit's mapped bones, in chain order.
BODIES = MappingProxyType({**{f: (f"{f}_proximal", f"{f}_middle", f"{f}_distal") for f in ("index", "middle", "ring", "little")},
                           "thumb": ("thumb_metacarpal", "thumb_proximal", "thumb_distal")})


def _meshes(obj):
    """The meshes the armature deforms (an Armature modifier on it)."""
    return [m for m in bpy.data.objects if m.type == "MESH"
            and any(mod.type == "ARMATURE" and mod.object == obj for mod in m.modifiers)]


def _key(obj, meshes):
    return tuple((m.name, m.data.name, len(m.data.vertices), len(m.vertex_groups),
                  tuple(round(v, 6) for row in m.matrix_world for v in row)) for m in meshes) + (
        tuple(round(v, 6) for row in obj.matrix_world for v in row),)


def _weighted(meshes, obj, names):
    """{bone name: (P, 3) armature-space rest positions of the vertices weighted to it by half or
    more} for the bones ``names``, over all ``meshes``."""
    out = {n: [] for n in names}
    to_armature = np.array(obj.matrix_world.inverted())
    for mesh in meshes:
        index = {g.index: g.name for g in mesh.vertex_groups if g.name in out}
        if not index:
            continue
        M = to_armature @ np.array(mesh.matrix_world)
        co = np.empty(3 * len(mesh.data.vertices))
        mesh.data.vertices.foreach_get("co", co)
        co = co.reshape(-1, 3) @ M[:3, :3].T + M[:3, 3]
        for i, v in enumerate(mesh.data.vertices):
            for g in v.groups:
                name = index.get(g.group)
                if name is not None and g.weight >= 0.5:
                    out[name].append(co[i])
    return {n: np.array(p).reshape(-1, 3) for n, p in out.items()}


def contact_shapes(obj, rig_hand, session_key=None):
    """The hand's :class:`core.contact.shapes.ContactShapes` from the skin around its bones, or
    None where the armature deforms no mesh or none is weighted to the hand's bones (its model's
    shapes then).  ``rig_hand``: the built hand's measured rig (its mapping, frame, scale)."""
    from ..session import SESSION

    meshes = _meshes(obj)
    if not meshes:
        return None
    key = (_key(obj, meshes), rig_hand.mapping.hand, tuple(sorted(rig_hand.mapping.digits.items())))
    held = SESSION.skins.get(session_key) if session_key is not None else None
    if held is not None and held[0] == key:
        return held[1]
    bones = obj.data.bones
    mapping = rig_hand.mapping
    chains = {d: [b for b in mapping.digits.get(d, ()) if b in bones] for d in BODIES}
    palm_bones = [mapping.hand] + [c.name for c in bones[mapping.hand].children
                                   if not any(c.name in chain for chain in chains.values())] if mapping.hand in bones else []
    points = _weighted(meshes, obj, {b for chain in chains.values() for b in chain} | set(palm_bones))
    scale = rig_hand.scale
    radii = []
    for digit, chain in chains.items():
        for bone, body in zip(chain, BODIES[digit]):
            b = bones[bone]
            r = capsule_radius(np.array(b.head_local), np.array(b.tail_local), points[bone])
            if r is not None:
                radii.append((body, r * scale))
    half = None
    if palm_bones:
        wrist = np.array(bones[mapping.hand].head_local)
        skin = np.concatenate([points[b] for b in palm_bones]) if palm_bones else np.zeros((0, 3))
        local = (skin - wrist) @ np.asarray(rig_hand.hand_frame) * scale  # into the palm's frame, metres
        palm = next(b for b in body_layout(rig_hand.geometry) if b.name == "palm")
        half = palm_half(local, np.asarray(palm.geom[1], dtype=float))
    shapes = ContactShapes(tuple(radii), half) if radii or half is not None else None
    if session_key is not None:
        SESSION.skins[session_key] = (key, shapes)
    return shapes


__all__ = ["BODIES", "contact_shapes"]
