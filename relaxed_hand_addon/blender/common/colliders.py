"""The armature's colliders as the frame pipeline's: each scene object made the primitive its
*Shape* says (sizes in metres, its scale applied), and its world pose at every frame of a shot."""

from __future__ import annotations

import bpy
import numpy as np

from ...core.contact import Collider, ColliderTrack
from ...core.errors import RelaxedHandError
from .handlers import frame_handlers_paused

# A flat mesh (a plane) collides as a box this thin on each side of it.
FLAT_HALF_THICKNESS_M = 0.002


def _unit(scene):
    return scene.unit_settings.scale_length or 1.0


def _split(matrix):
    """(rotation (3,3) with the scale taken out, scale (3,), translation (3,)) of a 4x4."""
    M = np.array(matrix, dtype=float)
    scale = np.linalg.norm(M[:3, :3], axis=0)
    if not np.all(np.isfinite(M)) or np.any(scale < 1e-12):
        return None
    return M[:3, :3] / scale, scale, M[:3, 3]


def _shape(entry, obj_eval, unit):
    """(core Collider, its frame in the object's frame: (rotation (3,3), centre (3,)), scale-free),
    from the evaluated object at its current scale.  Auto: a mesh that is its bounding box (a cube)
    or flat collides as a box, any other as its convex hull."""
    name, shape = obj_eval.name, entry.shape
    parts = _split(obj_eval.matrix_world)
    if parts is None:
        raise RelaxedHandError(f"The collider {name!r} has a zero or non-finite scale; give it a size.")
    _, scale, _ = parts
    eye, zero = np.eye(3), np.zeros(3)
    if obj_eval.type == "EMPTY":
        size = obj_eval.empty_display_size * scale * unit
        if shape == "PLANE" or (shape == "AUTO" and obj_eval.empty_display_type in ("PLAIN_AXES", "ARROWS")):
            return Collider(name, "plane"), (eye, zero)
        if shape in ("SPHERE",) or (shape == "AUTO" and obj_eval.empty_display_type == "SPHERE"):
            return Collider(name, "sphere", (float(np.max(size)),)), (eye, zero)
        if shape in ("BOX", "AUTO"):
            return Collider(name, "box", tuple(size)), (eye, zero)
        raise RelaxedHandError(f"The collider {name!r} is an empty: give it the shape Box, Sphere or Plane.")
    if obj_eval.type != "MESH" or not len(obj_eval.data.vertices):
        raise RelaxedHandError(f"The collider {name!r} is neither a mesh nor an empty; pick a mesh or an empty.")
    v = np.empty(len(obj_eval.data.vertices) * 3)
    obj_eval.data.vertices.foreach_get("co", v)
    points = v.reshape(-1, 3) * scale * unit  # in the object's unscaled frame, metres
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre, half = 0.5 * (lo + hi), 0.5 * (hi - lo)
    flat = half < 1e-6 * max(float(np.max(half)), 1e-12)
    if shape == "PLANE":
        return Collider(name, "plane"), (eye, zero)
    if shape == "SPHERE":
        return Collider(name, "sphere", (float(np.max(np.linalg.norm(points - centre, axis=1))),)), (eye, centre)
    if shape == "CAPSULE":
        axis = int(np.argmax(half))
        others = [i for i in range(3) if i != axis]
        r = float(np.max(half[others]))
        frame = np.eye(3)[:, [others[0], others[1], axis]]  # the capsule's z along the longest side
        if np.linalg.det(frame) < 0:
            frame[:, 0] *= -1.0
        return Collider(name, "capsule", (max(r, 1e-4), max(float(half[axis]) - r, 1e-4))), (frame, centre)
    if shape == "BOX" or (shape == "AUTO" and (flat.any() or _is_box(points, lo, hi))):
        return Collider(name, "box", tuple(np.where(flat, FLAT_HALF_THICKNESS_M, half))), (eye, centre)
    return Collider(name, "hull", points=points), (eye, zero)


def _is_box(points, lo, hi) -> bool:
    """Whether a mesh's convex hull is its bounding box (every corner of the box is one of its
    vertices): Auto collides it as the box, the same shape at a primitive's cost."""
    tol = 1e-6 * max(float(np.max(hi - lo)), 1e-12)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    return all(float(np.min(np.max(np.abs(points - c), axis=1))) <= tol for c in corners)


def _animated(obj) -> bool:
    """Whether an object's world pose can change from frame to frame."""
    o = obj
    while o is not None:
        ad = o.animation_data
        if len(o.constraints) or (ad is not None and (ad.action is not None or len(ad.drivers) or len(ad.nla_tracks))):
            return True
        o = o.parent
    return False


def _own_arm(obj, hand):
    """The bones of the hand's own arm (its forearm, the bones above it up to its upper arm, the
    hand's mapped bones): a collider parented to one of them moves with the hand itself."""
    bones = obj.data.bones
    own = {getattr(hand, f"bone_{f}") for f in ("forearm", "hand")} - {""}
    forearm = bones.get(hand.bone_forearm)
    if forearm is not None and forearm.parent is not None:
        own.add(forearm.parent.name)
    from .hand_props import mapping_from_props

    return own | set(mapping_from_props(hand).bones())


def _entries(obj, hand):
    """The armature's colliders a hand can rest on: all but those on its own arm."""
    own = _own_arm(obj, hand) if hand is not None else set()
    return [c for c in obj.relaxed_hand.colliders if c.object is not None
            and not (c.object.parent == obj and c.object.parent_type == "BONE" and c.object.parent_bone in own)]


def collider_tracks(scene, obj, frames, hand=None) -> list:
    """The colliders (:class:`core.contact.ColliderTrack` s) ``hand`` rests on (the armature's,
    but those on its own arm) at ``frames`` (whole frames, those of a shot): a static object's
    pose once, an animated one's read at each frame from the evaluated scene (the add-on's
    handlers paused; the scene put back after)."""
    entries = _entries(obj, hand)
    if not entries:
        return []
    frames = [int(f) for f in frames]
    poses = {i: [] for i in range(len(entries))}
    moving = [i for i, e in enumerate(entries) if _animated(e.object)]
    if moving:
        back = scene.frame_current
        with frame_handlers_paused():
            try:
                for f in frames:
                    scene.frame_set(f)
                    dg = bpy.context.evaluated_depsgraph_get()
                    for i in moving:
                        poses[i].append(np.array(entries[i].object.evaluated_get(dg).matrix_world, dtype=float))
            finally:
                scene.frame_set(back)
    return _tracks(scene, entries, frames, poses)


def _tracks(scene, entries, frames, poses):
    """ColliderTracks of ``entries`` at ``frames``: their world matrices ``poses`` {entry index:
    [4x4 per frame]} where given, else their current one at every frame."""
    unit = _unit(scene)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    out = []
    for i, entry in enumerate(entries):
        evaluated = entry.object.evaluated_get(depsgraph)
        collider, (frame, centre) = _shape(entry, evaluated, unit)
        mats = poses.get(i) or [np.array(evaluated.matrix_world, dtype=float)] * len(frames)
        P, R = np.empty((len(frames), 3)), np.empty((len(frames), 3, 3))
        for k, M in enumerate(mats):
            parts = _split(M)
            if parts is None:
                raise RelaxedHandError(f"The collider {entry.object.name!r} has a zero or non-finite scale at frame "
                                       f"{frames[k]}.")
            rot, _, loc = parts
            R[k] = rot @ frame
            P[k] = loc * unit + rot @ centre
        out.append(ColliderTrack(collider, P, R))
    return out


def static_contact(scene, obj, hand, rig_hand=None):
    """(key, colliders, (positions (C, 3), rotations (C, 3, 3)), skin) of the colliders ``hand``
    rests on that do not move (what the live preview rests it on), or None where it has none; made
    once per distinct key (objects, shapes, meshes, scales and poses) and kept in the session.
    ``skin``: the hand's collision shapes from its skin (read with the colliders, from
    ``rig_hand``, the built hand's measured rig), or None."""
    from ..session import SESSION, hand_key
    from .skin import contact_shapes

    slot = hand_key(obj, hand.side)
    entries = [c for c in _entries(obj, hand) if not _animated(c.object)]
    if not entries:
        SESSION.colliders.pop(slot, None)
        return None
    key = tuple((e.object.name, e.shape, getattr(e.object.data, "name", ""),
                 len(e.object.data.vertices) if e.object.type == "MESH" else 0,
                 tuple(round(v, 9) for row in e.object.matrix_world for v in row)) for e in entries)
    held = SESSION.colliders.get(slot)
    if held is not None and held[0][:-1] == key:
        return held
    tracks = _tracks(scene, entries, [scene.frame_current], {})
    shapes = contact_shapes(obj, rig_hand, slot) if rig_hand is not None else None
    made = (key + ((None if shapes is None else shapes.key()),), [t.collider for t in tracks],
            (np.array([t.positions[0] for t in tracks]), np.array([t.rotations[0] for t in tracks])), shapes)
    SESSION.colliders[slot] = made
    return made


def live_contact(scene, obj, hand, rig_hand=None, depsgraph=None):
    """The colliders ``hand`` rests on, moving ones too, for a live frame: (key, colliders, poses
    now ((C, 3) positions, (C, 3, 3) rotations, read from the evaluated scene), skin, moving),
    or None where it has none.  ``key`` names what the shapes were made from (objects, shapes,
    meshes; a still object's pose too), ``moving`` whether any can move from frame to frame; the
    shapes and the skin (see :func:`static_contact`) are made once per key and kept in the session."""
    from ..session import SESSION, hand_key
    from .skin import contact_shapes

    slot = hand_key(obj, hand.side)
    entries = _entries(obj, hand)
    if not entries:
        SESSION.colliders.pop((slot, "live"), None)
        return None
    animated = [_animated(e.object) for e in entries]
    key = tuple((e.object.name, e.shape, getattr(e.object.data, "name", ""),
                 len(e.object.data.vertices) if e.object.type == "MESH" else 0,
                 None if a else tuple(round(v, 9) for row in e.object.matrix_world for v in row))
                for e, a in zip(entries, animated))
    held = SESSION.colliders.get((slot, "live"))
    if held is None or held[0] != key:
        unit = _unit(scene)
        depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
        shapes = [_shape(e, e.object.evaluated_get(depsgraph), unit) for e in entries]
        skin = contact_shapes(obj, rig_hand, slot) if rig_hand is not None else None
        held = (key, shapes, skin)
        SESSION.colliders[(slot, "live")] = held
    _, shapes, skin = held
    depsgraph = depsgraph or bpy.context.evaluated_depsgraph_get()
    unit = _unit(scene)
    P, R = np.empty((len(entries), 3)), np.empty((len(entries), 3, 3))
    for i, (entry, (_, (frame, centre))) in enumerate(zip(entries, shapes)):
        parts = _split(entry.object.evaluated_get(depsgraph).matrix_world)
        if parts is None:
            raise RelaxedHandError(f"The collider {entry.object.name!r} has a zero or non-finite scale; give it a size.")
        rot, _, loc = parts
        R[i], P[i] = rot @ frame, loc * unit + rot @ centre
    full = key + ((None if skin is None else skin.key()),)
    return full, [c for c, _ in shapes], (P, R), skin, any(animated)


def set_colliders(obj, objects) -> list:
    """Make ``objects`` (objects or names) the armature's colliders, each with the shape Auto
    (kept for an object that was one already); returns their names."""
    found = []
    for o in objects:
        target = bpy.data.objects.get(o) if isinstance(o, str) else o
        if target is None or not isinstance(target, bpy.types.Object):
            raise RelaxedHandError(f"There is no object {o!r} to rest the hands on; check the name.")
        if target == obj:
            raise RelaxedHandError(f"The armature {obj.name!r} cannot be its own collider; add body colliders instead.")
        if target.type not in ("MESH", "EMPTY"):
            raise RelaxedHandError(f"The collider {target.name!r} is neither a mesh nor an empty; pick a mesh or an empty.")
        if target not in found:
            found.append(target)
    shapes = {c.object.name: c.shape for c in obj.relaxed_hand.colliders if c.object is not None}
    obj.relaxed_hand.colliders.clear()
    for target in found:
        entry = obj.relaxed_hand.colliders.add()
        entry.object = target
        entry.shape = shapes.get(target.name, "AUTO")
    return [t.name for t in found]


def describe(obj) -> list:
    """One phrase per collider for reports: "Table (box)"."""
    return [f"{c.object.name} ({c.shape.lower()})" for c in obj.relaxed_hand.colliders if c.object is not None]


__all__ = ["collider_tracks", "describe", "set_colliders", "static_contact"]
