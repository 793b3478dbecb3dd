"""Hand geometry: segment lengths and joint positions in metres, hand-local frame.

Hand-local frame (docs/conventions.md): origin at the wrist joint centre, x distal
(along the middle finger), z dorsal, y = z x x (toward the thumb on a right
hand, away from it on a left hand).  Positions describe the hand at zero joint
angles: every finger straight along its ``direction``, thumb along its own.
The forearm frame is this frame at a neutral wrist.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from . import paper_data
from .dofs import FINGERS
from ..errors import GeometryError

SIDES = ("right", "left")


@dataclass(frozen=True)
class FingerGeometry:
    """One finger 2-5: MCP joint position, straight direction, phalanx lengths and radii."""

    mcp: tuple  # (x, y, z) m, hand frame
    direction: tuple  # unit vector of the straight finger, hand frame
    lengths: tuple  # proximal, middle, distal phalanx (m)
    radii: tuple  # capsule radius of each phalanx (m)


@dataclass(frozen=True)
class ThumbGeometry:
    """The thumb: CMC joint position, metacarpal direction at zero angles, lengths, radii.

    ``nail_angle`` is the fixed anatomical turn of the thumb's phalanges about
    their own axis, from facing dorsal toward facing the thumb side (radians):
    it sets the plane in which thumb MCP and IP flexion curl.
    """

    cmc: tuple
    direction: tuple
    lengths: tuple  # metacarpal, proximal, distal phalanx (m)
    radii: tuple
    nail_angle: float = math.radians(60.0)


@dataclass(frozen=True)
class HandGeometry:
    """The whole hand, in metres, in the hand-local frame of its own side."""

    side: str
    fingers: dict  # finger name -> FingerGeometry
    thumb: ThumbGeometry
    palm_length: float  # wrist to knuckle line (m)
    palm_breadth: float
    palm_thickness: float
    forearm_length: float = 0.26
    density: float = paper_data.TISSUE_DENSITY_KG_M3
    extras: dict = field(default_factory=dict)

    @property
    def thumb_sign(self):
        """+1 if the thumb lies toward +y (right hand), -1 otherwise."""
        return 1.0 if self.side == "right" else -1.0

    def to_dict(self):
        """Plain JSON-serialisable dict."""
        d = asdict(self)
        d["fingers"] = {k: asdict(v) for k, v in self.fingers.items()}
        return d

    @staticmethod
    def from_dict(d):
        """Inverse of :meth:`to_dict`; validates the result."""
        try:
            fingers = {
                k: FingerGeometry(**{kk: tuple(vv) for kk, vv in v.items()}) for k, v in d["fingers"].items()
            }
            t = dict(d["thumb"])
            thumb = ThumbGeometry(
                cmc=tuple(t["cmc"]),
                direction=tuple(t["direction"]),
                lengths=tuple(t["lengths"]),
                radii=tuple(t["radii"]),
                nail_angle=float(t["nail_angle"]),
            )
            g = HandGeometry(
                side=str(d["side"]),
                fingers=fingers,
                thumb=thumb,
                palm_length=float(d["palm_length"]),
                palm_breadth=float(d["palm_breadth"]),
                palm_thickness=float(d["palm_thickness"]),
                forearm_length=float(d.get("forearm_length", 0.26)),
                density=float(d.get("density", paper_data.TISSUE_DENSITY_KG_M3)),
                extras=dict(d.get("extras", {})),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise GeometryError(f"The hand geometry record is incomplete or malformed ({exc}).") from None
        validate(g)
        return g

    def segment_lengths(self):
        """{'index': (...), ..., 'thumb': (...)} segment lengths in metres."""
        out = {f: tuple(self.fingers[f].lengths) for f in FINGERS}
        out["thumb"] = tuple(self.thumb.lengths)
        return out


def _unit(v, what):
    v = np.asarray(v, dtype=float)
    n = float(np.linalg.norm(v))
    if not np.all(np.isfinite(v)) or n < 1e-9:
        raise GeometryError(f"The {what} direction is zero or not finite.")
    return tuple(float(x) for x in v / n)


def validate(g: HandGeometry) -> None:
    """Raise GeometryError with one sentence if the geometry cannot make a hand."""
    if g.side not in SIDES:
        raise GeometryError(f"The hand side must be 'right' or 'left', not {g.side!r}.")
    if set(g.fingers) != set(FINGERS):
        raise GeometryError(f"The hand geometry needs the fingers {', '.join(FINGERS)}.")
    for name, value in (
        ("palm length", g.palm_length),
        ("palm breadth", g.palm_breadth),
        ("palm thickness", g.palm_thickness),
        ("forearm length", g.forearm_length),
        ("tissue density", g.density),
    ):
        if not (math.isfinite(value) and value > 0):
            raise GeometryError(f"The {name} must be a positive finite number, not {value!r}.")
    chains = [(f, g.fingers[f].mcp, g.fingers[f].direction, g.fingers[f].lengths, g.fingers[f].radii, 3) for f in FINGERS]
    chains.append(("thumb", g.thumb.cmc, g.thumb.direction, g.thumb.lengths, g.thumb.radii, 3))
    for name, pos, direction, lengths, radii, n in chains:
        if len(pos) != 3 or not all(math.isfinite(x) for x in pos):
            raise GeometryError(f"The {name} joint position is not a finite 3-vector.")
        _unit(direction, name)
        if len(lengths) != n or len(radii) != n:
            raise GeometryError(f"The {name} needs {n} segment lengths and radii.")
        for seg_len, rad in zip(lengths, radii):
            if not (math.isfinite(seg_len) and seg_len > 1e-4):
                raise GeometryError(f"The {name} has a zero-length or non-finite segment ({seg_len!r} m).")
            if not (math.isfinite(rad) and 0 < rad < seg_len * 4 + 0.05):
                raise GeometryError(f"The {name} has an impossible segment radius ({rad!r} m).")
    if max(g.palm_length, g.palm_breadth) > 2.0:
        raise GeometryError(
            f"The hand is {g.palm_length:.2f} m long: the geometry must be in metres (check the rig's scale)."
        )
    if not math.isfinite(g.thumb.nail_angle):
        raise GeometryError("The thumb nail angle is not finite.")
    return g


def default_hand(side: str = "right", hand_length: float = paper_data.DEFAULT_HAND_LENGTH_M) -> HandGeometry:
    """An adult hand from published proportions ([BAG92] ratios, see paper_data).

    ``hand_length`` is wrist crease to the middle fingertip, in metres.
    """
    if side not in SIDES:
        raise GeometryError(f"The hand side must be 'right' or 'left', not {side!r}.")
    hl = float(hand_length)
    if not (math.isfinite(hl) and 0.02 < hl < 1.0):
        raise GeometryError(f"The hand length must be between 0.02 and 1 m, not {hand_length!r}.")
    breadth = paper_data.HAND_BREADTH_RATIO * hl
    carpal = 0.072 * hl  # wrist crease to the CMC joints: HL minus the middle finger's chain
    # Knuckle spread across the breadth, index on the thumb side (+y, right hand).
    lateral = {"index": 0.34, "middle": 0.11, "ring": -0.11, "little": -0.33}
    radius_ratio = {"index": 0.050, "middle": 0.052, "ring": 0.049, "little": 0.044}
    fingers = {}
    for f in FINGERS:
        ratios = paper_data.SEGMENT_LENGTH_RATIOS[f]
        meta, lens = ratios[0], ratios[1:]
        r0 = radius_ratio[f] * hl
        fingers[f] = FingerGeometry(
            mcp=(carpal + meta * hl, lateral[f] * breadth, 0.0),
            direction=(1.0, 0.0, 0.0),
            lengths=tuple(x * hl for x in lens),
            radii=(r0, 0.9 * r0, 0.8 * r0),
        )
    t = paper_data.SEGMENT_LENGTH_RATIOS["thumb"]
    thumb = ThumbGeometry(
        cmc=(0.075 * hl, 0.30 * breadth, -0.035 * hl),
        direction=(1.0, 0.0, 0.0),
        lengths=tuple(x * hl for x in t),
        radii=(0.068 * hl, 0.058 * hl, 0.050 * hl),
    )
    g = HandGeometry(
        side="right",
        fingers=fingers,
        thumb=thumb,
        palm_length=carpal + 0.373 * hl,
        palm_breadth=breadth,
        palm_thickness=0.15 * hl,
        forearm_length=1.37 * hl,
    )
    validate(g)
    return g if side == "right" else mirrored(g)


def _mirror_vec(v):
    return (float(v[0]), -float(v[1]), float(v[2]))


def mirrored(g: HandGeometry) -> HandGeometry:
    """The same hand for the other side (y -> -y in the hand frame)."""
    fingers = {
        f: replace(fg, mcp=_mirror_vec(fg.mcp), direction=_mirror_vec(fg.direction)) for f, fg in g.fingers.items()
    }
    thumb = replace(g.thumb, cmc=_mirror_vec(g.thumb.cmc), direction=_mirror_vec(g.thumb.direction))
    return replace(g, side="left" if g.side == "right" else "right", fingers=fingers, thumb=thumb)


def scaled(g: HandGeometry, factor: float) -> HandGeometry:
    """The same hand uniformly scaled by ``factor`` (lengths, positions and radii)."""
    s = float(factor)

    def sv(v):
        return tuple(float(x) * s for x in v)

    fingers = {
        f: replace(fg, mcp=sv(fg.mcp), lengths=sv(fg.lengths), radii=sv(fg.radii)) for f, fg in g.fingers.items()
    }
    thumb = replace(g.thumb, cmc=sv(g.thumb.cmc), lengths=sv(g.thumb.lengths), radii=sv(g.thumb.radii))
    return replace(
        g,
        fingers=fingers,
        thumb=thumb,
        palm_length=g.palm_length * s,
        palm_breadth=g.palm_breadth * s,
        palm_thickness=g.palm_thickness * s,
        forearm_length=g.forearm_length * s,
    )
