"""A hand's properties to and from the plain data the rig and core layers take."""

import math

from ...rig.mapping import DIGITS, SEGMENTS, HandMapping


def mapping_from_props(hand):
    """A HandMapping from a hand's bone fields."""
    digits = {}
    for d in DIGITS:
        chain = [getattr(hand, f"bone_{d}_{i + 1}") for i in range(SEGMENTS)]
        chain = [c for c in chain if c]
        if chain:
            digits[d] = chain
    m = HandMapping(side=hand.side, forearm=hand.bone_forearm, hand=hand.bone_hand, digits=digits,
                    source="manual" if hand.manual_mapping else "names")
    missing = [d for d in DIGITS if d not in digits]
    m.skipped = [f"{d} (no bones)" for d in missing]
    return m


def mapping_to_props(hand, mapping):
    hand.side = mapping.side
    hand.bone_forearm = mapping.forearm
    hand.bone_hand = mapping.hand
    for d in DIGITS:
        chain = list(mapping.digits.get(d, ()))
        for i in range(SEGMENTS):
            setattr(hand, f"bone_{d}_{i + 1}", chain[i] if i < len(chain) else "")


def set_points_rad(hand):
    return [math.radians(v) for v in hand.set_points_deg]
