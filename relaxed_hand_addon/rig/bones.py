"""The rig layer's plain data: a bone table row and the bones of one hand."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..core.hand.dofs import FINGERS

DIGITS = ("thumb",) + FINGERS
SEGMENTS = 3  # per digit: thumb metacarpal, proximal, distal; finger proximal, middle, distal


@dataclass(frozen=True)
class Bone:
    name: str
    parent: str  # "" for a root bone
    head: tuple  # (x, y, z) rest head, armature space
    tail: tuple  # (x, y, z) rest tail


@dataclass
class HandMapping:
    """The bones of one hand.  ``digits`` maps a digit to its 1-3 bones, proximal first."""

    side: str  # "left" or "right"
    forearm: str
    hand: str
    digits: dict = field(default_factory=dict)
    source: str = "names"  # "names", "topology" or "manual"
    skipped: list = field(default_factory=list)

    def bones(self) -> list:
        """Every mapped bone name, forearm first."""
        out = [self.forearm, self.hand]
        for d in DIGITS:
            out += list(self.digits.get(d, ()))
        return out

    def to_dict(self) -> dict:
        return {
            "side": self.side,
            "forearm": self.forearm,
            "hand": self.hand,
            "digits": {k: list(v) for k, v in self.digits.items()},
            "source": self.source,
            "skipped": list(self.skipped),
        }

    @staticmethod
    def from_dict(d: dict) -> "HandMapping":
        return HandMapping(
            side=d["side"],
            forearm=d["forearm"],
            hand=d["hand"],
            digits={k: list(v) for k, v in d.get("digits", {}).items()},
            source=d.get("source", "manual"),
            skipped=list(d.get("skipped", [])),
        )
