"""From a rig's rest bones to the core's hand: frames, segment lengths, rest angles.

Pure numpy on the plain bone table of :mod:`.mapping` (no bpy).  Every axis comes
from the rest *positions* of the bones (palm plane, finger chains, thumb
side, left/right), never from bone roll, and lengths are scaled to metres by
the armature's world scale, so the same hand built in centimetres or rolled
differently gives the same model.

Frames (docs/conventions.md): hand frame x distal (wrist to the middle knuckle), z
dorsal, y = z x x (toward the thumb on a right hand).  The forearm frame is
the hand frame at a neutral wrist: x along the forearm bone, z the hand's
dorsal axis made perpendicular to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np

from ..core.hand import dofs, geometry
from ..core.hand.dofs import DOF_INDEX, FINGERS
from ..core.errors import GeometryError
from ..core.hand.geometry import HandGeometry
from .bones import Bone, HandMapping

# model body of each digit segment, in the order of HandMapping.digits[digit]
BODIES = {
    "thumb": ("thumb_metacarpal", "thumb_proximal", "thumb_distal"),
    **{f: (f"{f}_proximal", f"{f}_middle", f"{f}_distal") for f in FINGERS},
}
MIN_BEND = math.radians(3.0)  # a thumb chain straighter than this has no curl plane


def _unit(v, what):
    v = np.asarray(v, dtype=float)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n < 1e-9:
        raise GeometryError(f"The rig's {what} is degenerate (zero length or coincident bones).")
    return v / n


@dataclass
class RigHand:
    """A mapped hand measured from its rig: what the core needs, and what posing needs."""

    mapping: HandMapping
    geometry: HandGeometry  # metres
    rest_angles: np.ndarray  # (23,) the rig's rest pose, anatomical radians
    hand_frame: np.ndarray  # (3,3) columns x, y, z in armature space (rest)
    forearm_frame: np.ndarray  # (3,3) forearm frame in armature space (rest)
    scale: float  # metres per armature unit
    bone_lengths: dict = field(default_factory=dict)  # mapped bone -> rest length (m)
    notes: list = field(default_factory=list)  # sentences on what the measurement had to assume

    @property
    def side(self) -> str:
        return self.mapping.side


def _vec(bones, name, end):
    return np.asarray(getattr(bones[name], end), dtype=float)


def measure(bones: Mapping[str, Bone], mapping: HandMapping, scale: float = 1.0) -> RigHand:
    """Measure a mapped hand: a RigHand.  ``bones`` is the rest bone table, armature space."""
    if not (math.isfinite(scale) and scale > 0):
        raise GeometryError("The armature's scale is zero or not finite.")
    for name in mapping.bones():
        if name not in bones:
            raise GeometryError(f"The mapped bone {name!r} is not in the armature.")
        b = bones[name]
        if not (np.all(np.isfinite(b.head)) and np.all(np.isfinite(b.tail))):
            raise GeometryError(f"The bone {name!r} has a non-finite rest position.")
        length = np.linalg.norm(np.subtract(b.tail, b.head)) * scale
        if length < 1e-4:  # 0.1 mm: no hand bone is that short; the measurement would be noise
            raise GeometryError(f"The bone {name!r} is degenerate: {1000 * length:.3g} mm long.")
    s = 1.0 if mapping.side == "right" else -1.0
    digits = mapping.digits
    wrist = _vec(bones, mapping.hand, "head")
    bases = {d: _vec(bones, digits[d][0], "head") for d in FINGERS if digits.get(d)}
    if not bases:
        raise GeometryError("The hand has no finger bones, so its palm cannot be measured.")
    # Distal axis: wrist to the middle knuckle (or the mean of those present).
    knuckle = bases.get("middle", np.mean(list(bases.values()), axis=0))
    x = _unit(knuckle - wrist, "palm (wrist to knuckles)")
    # Toward the thumb: across the knuckles from the little side to the index side,
    # or toward the thumb's base when a side is missing.
    if "index" in bases and "little" in bases:
        across = bases["index"] - bases["little"]
    elif "index" in bases and "ring" in bases:
        across = bases["index"] - bases["ring"]
    elif digits.get("thumb"):
        across = _vec(bones, digits["thumb"][0], "head") - wrist
    else:
        raise GeometryError("The hand needs an index and a little/ring finger, or a thumb, to find its thumb side.")
    across = across - x * (across @ x)
    toward_thumb = _unit(across, "knuckle line")
    y = s * toward_thumb
    z = np.cross(x, y)
    H = np.column_stack([x, y, z])

    f_dir = _unit(_vec(bones, mapping.forearm, "tail") - _vec(bones, mapping.forearm, "head"), "forearm bone")
    z_f = z - f_dir * (z @ f_dir)
    z_f = _unit(z_f, "forearm-to-hand angle (hand folded onto the forearm)")
    F = np.column_stack([f_dir, np.cross(z_f, f_dir), z_f])

    q = np.array(dofs.default_rest_angles())  # unmapped DOFs keep the paper's rest
    # Wrist: R = Ry(flex) Rz(-s dev) takes the forearm frame to the hand frame.
    hx = F.T @ x
    q[DOF_INDEX["wrist_deviation"]] = math.asin(np.clip(-s * hx[1], -1, 1))
    q[DOF_INDEX["wrist_flexion"]] = math.atan2(-hx[2], hx[0])

    def local(v):
        return H.T @ v

    default = geometry.default_hand(mapping.side, hand_length=_hand_length(bases, wrist, scale))
    fingers = {}
    lengths = {}
    notes = []
    for f in FINGERS:
        chain = digits.get(f, [])
        dflt = default.fingers[f]
        if not chain:
            fingers[f] = dflt
            continue
        segs, spans = _segments(bones, chain, scale, dflt.lengths, notes)
        for b in chain:
            lengths[b] = np.linalg.norm(_vec(bones, b, "tail") - _vec(bones, b, "head")) * scale
        seg_lengths = list(segs) + [dflt.lengths[i] * segs[-1] / dflt.lengths[len(segs) - 1] for i in range(len(segs), 3)]
        mcp = local(bases[f] - wrist) * scale
        fingers[f] = geometry.FingerGeometry(
            mcp=tuple(mcp), direction=(1.0, 0.0, 0.0), lengths=tuple(seg_lengths),
            radii=tuple(r * seg_lengths[0] / dflt.lengths[0] for r in dflt.radii),
        )
        dirs = [local(_unit(v, f"bone {b!r}")) for b, v in zip(chain, spans)]
        d = dirs[0]
        flex = math.asin(np.clip(-d[2], -1, 1))
        abd = math.atan2(s * d[1], d[0])
        q[DOF_INDEX[f"{f}_mcp_flexion"]] = flex
        q[DOF_INDEX[f"{f}_mcp_abduction"]] = abd
        # Frame of the proximal phalanx: Rz(s abd) Ry(flex).
        R = _rz(s * abd) @ _ry(flex)
        for joint, dv in zip(("pip", "dip"), dirs[1:]):
            theta = math.atan2(-dv @ R[:, 2], dv @ R[:, 0])
            q[DOF_INDEX[f"{f}_{joint}_flexion"]] = theta
            R = R @ _ry(theta)

    thumb_chain = digits.get("thumb", [])
    tg = default.thumb
    if thumb_chain:
        segs, spans = _segments(bones, thumb_chain, scale, tg.lengths, notes)
        for b in thumb_chain:
            lengths[b] = np.linalg.norm(_vec(bones, b, "tail") - _vec(bones, b, "head")) * scale
        seg_lengths = list(segs) + [tg.lengths[i] * segs[-1] / tg.lengths[len(segs) - 1] for i in range(len(segs), 3)]
        dirs = [local(_unit(v, f"bone {b!r}")) for b, v in zip(thumb_chain, spans)]
        d1 = dirs[0]
        abd = math.atan2(s * d1[1], d1[0])
        flex = math.asin(np.clip(-d1[2], -1, 1))
        R1 = _rz(s * abd) @ _ry(flex)  # CMC rotation 0 at rest
        nail = tg.nail_angle
        if len(dirs) > 1:
            axis = np.cross(d1, dirs[1])
            if np.linalg.norm(axis) > math.sin(MIN_BEND):
                # The curl plane fixes the nail angle: flexion (+y of the phalanx) about this axis.
                a = R1.T @ (axis / np.linalg.norm(axis))
                nail = math.atan2(-s * a[2], a[1])
        q[DOF_INDEX["thumb_cmc_abduction"]] = abd
        q[DOF_INDEX["thumb_cmc_flexion"]] = flex
        q[DOF_INDEX["thumb_cmc_rotation"]] = 0.0
        R = R1 @ _rx(-s * nail)
        for name, dv in zip(("thumb_mcp_flexion", "thumb_ip_flexion"), dirs[1:]):
            theta = math.atan2(-dv @ R[:, 2], dv @ R[:, 0])
            q[DOF_INDEX[name]] = theta
            R = R @ _ry(theta)
        thumb = geometry.ThumbGeometry(
            cmc=tuple(local(_vec(bones, thumb_chain[0], "head") - wrist) * scale),
            direction=(1.0, 0.0, 0.0), lengths=tuple(seg_lengths),
            radii=tuple(r * seg_lengths[0] / tg.lengths[0] for r in tg.radii), nail_angle=nail,
        )
    else:
        thumb = tg
    lengths[mapping.hand] = np.linalg.norm(knuckle - wrist) * scale
    lengths[mapping.forearm] = np.linalg.norm(
        _vec(bones, mapping.forearm, "tail") - _vec(bones, mapping.forearm, "head")) * scale
    ys = [fingers[f].mcp[1] for f in FINGERS]
    palm_length = float(np.mean([fingers[f].mcp[0] for f in FINGERS]))
    _check_size(palm_length, mapping.hand)
    g = geometry.HandGeometry(
        side=mapping.side, fingers=fingers, thumb=thumb,
        palm_length=max(palm_length, 1e-3), palm_breadth=max(max(ys) - min(ys), 0.3 * palm_length) * 1.25,
        palm_thickness=0.34 * palm_length, forearm_length=lengths[mapping.forearm],
    )
    geometry.validate(g)
    return RigHand(mapping=mapping, geometry=g, rest_angles=q, hand_frame=H, forearm_frame=F, scale=scale,
                   bone_lengths=lengths, notes=notes)


# A digit's last bone whose own length is off its neighbour's by more than this factor (either
# way, against the hand's proportions) is not taken as anatomy: importers make leaf bones up.
LEAF_TOLERANCE = 2.5


def _segments(bones, chain, scale, proportions, notes):
    """(segment lengths in metres, segment vectors in armature units) of a digit's chain.

    A bone with a child in the chain spans from its head to its child's head (the joint
    spacing: imported rigs' tails need not sit on the next joint); the last bone spans its
    own head to tail, unless that length is off the segment before it by more than
    LEAF_TOLERANCE against the hand's proportions (glTF, FBX and BVH importers invent leaf
    lengths), when the proportions give it and ``notes`` says which bone."""
    heads = [_vec(bones, b, "head") for b in chain]
    spans = [heads[k + 1] - heads[k] for k in range(len(chain) - 1)]
    last = _vec(bones, chain[-1], "tail") - heads[-1]
    spans.append(last)
    segs = [float(np.linalg.norm(v)) * scale for v in spans]
    k = len(chain) - 1
    if k >= 1 and segs[k - 1] > 0:
        expected = segs[k - 1] * proportions[k] / proportions[k - 1]
        if not expected / LEAF_TOLERANCE <= segs[k] <= expected * LEAF_TOLERANCE:
            notes.append(
                f"The last bone {chain[-1]!r} is {segs[k] / expected:.3g} times as long as its place in the hand "
                f"implies (imported leaf bones often are): its length was taken from the hand's proportions "
                f"({1000 * expected:.1f} mm)."
            )
            segs[k] = expected
            spans[k] = last / max(np.linalg.norm(last), 1e-12) * expected / scale
    for b, L in zip(chain, segs):
        if L < 1e-4:
            raise GeometryError(f"The bone {b!r} ends where the next finger joint starts: its segment is "
                                f"{1000 * L:.3g} mm long.")
    return segs, spans


# A palm (wrist to knuckles) longer than this is a rig in other units than its scale says.
MAX_PALM_M = 1.0


class UnitsError(GeometryError):
    """The rig measures as no human hand does: its units are not what its scale says.
    ``factor`` is the power of ten that would bring it to a human size."""

    def __init__(self, message, factor):
        super().__init__(message)
        self.factor = factor


def _check_size(palm_length, hand_bone):
    if palm_length > MAX_PALM_M:
        factor = 10.0 ** round(math.log10(palm_length / 0.1))
        raise UnitsError(
            f"The hand at {hand_bone!r} is {palm_length:.2f} m from wrist to knuckles, about {factor:g} times "
            f"a human hand: the rig's units are not metres (centimetres, most likely).", factor)


def _hand_length(bases, wrist, scale):
    # Default proportions put the knuckles at 0.445 hand lengths from the wrist.
    reach = np.mean([np.linalg.norm(b - wrist) for b in bases.values()]) * scale
    return float(np.clip(reach / 0.445, 0.03, 0.9))


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


__all__ = ["BODIES", "RigHand", "measure"]
