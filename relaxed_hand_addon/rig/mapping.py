"""Finding the hands of a rig: which bone is the forearm, the hand, each finger segment.

Works on a plain bone table (no bpy), so it is testable alone: ``bones`` maps a
bone name to a :class:`Bone` (parent name, head and tail in armature space).
Known naming conventions are tried first (Rigify metarig and generated rigs,
Mixamo, Unreal Mannequin UE4/UE5, VRM/VRoid, Auto-Rig Pro, MakeHuman/MPFB, Daz
Genesis, CMU-style BVH); a hand the names do not reveal is found from the
bone tree's shape and geometry.  A manual mapping overrides both.
"""

from __future__ import annotations

import re
from typing import Mapping, Optional, Sequence

import numpy as np

from ..core.hand.dofs import FINGERS
from .bones import DIGITS, SEGMENTS, Bone, HandMapping  # noqa: F401 (re-exported)
from . import conventions as conv


# --- names (the tables are in conventions.py) --------------------------------------


def _base(name):
    return name.split(conv.NAMESPACE_SEPARATOR)[-1]


def side_of(name: str) -> Optional[str]:
    """'left', 'right' or None from a bone name."""
    base = _base(name)
    m = conv.GLUED_SIDE.match(base)
    if m:
        return conv.GLUED_SIDE_NAMES[m.group(1)]
    for pattern, side in conv.SIDE_PATTERNS:
        if pattern.search(base):
            return side
    return None


def _clean(name):
    low = conv.GLUED_SIDE.sub("", _base(name)).lower()
    for pattern, replacement in conv.NAME_CLEANUPS:
        low = pattern.sub(replacement, low)
    return low


def _is_helper(name):
    return bool(conv.HELPER_PREFIX.match(_base(name)))


def _digit_of(low):
    for digit, words in conv.DIGIT_WORDS:
        for word, whole in words:
            if re.search(word + r"(?![a-z])", low) or (not whole and low.startswith(word)):
                return digit
    return None


def role_of(name: str) -> tuple:
    """(role, digit) guessed from a name: role in 'forearm', 'hand', 'digit', 'metacarpal'."""
    low = _clean(name)
    if conv.HELPER_PREFIX.match(low):
        return None, None
    digit = _digit_of(low)
    if digit is not None:
        if conv.METACARPAL.search(low) and digit != "thumb":
            return "metacarpal", digit
        return "digit", digit
    if conv.METACARPAL.search(low):
        return "metacarpal", None
    for role, pattern, veto in conv.LIMB_ROLES:
        if pattern.search(low) and not (veto is not None and veto.search(low)):
            return role, None
    return None, None


def _children(bones):
    kids = {n: [] for n in bones}
    for n, b in bones.items():
        if b.parent in kids:
            kids[b.parent].append(n)
    return kids


def _descendants(bones, kids, root):
    out, stack = [], list(kids[root])
    while stack:
        n = stack.pop()
        out.append(n)
        stack.extend(kids[n])
    return out


def _chain_from(bones, kids, start, allowed):
    """Follow the single most 'distal' child while it stays in ``allowed``."""
    chain = [start]
    while True:
        nxt = [c for c in kids[chain[-1]] if c in allowed]
        if not nxt:
            return chain
        # Prefer the child whose head sits at this bone's tail (connected).
        tail = np.asarray(bones[chain[-1]].tail)
        nxt.sort(key=lambda c: np.linalg.norm(np.asarray(bones[c].head) - tail))
        chain.append(nxt[0])


def _prefer_controls(names):
    """Of names that differ only by a helper prefix (DEF-, ORG-), keep the control."""
    return [n for n in names if not _is_helper(n)]


def hands_by_name(bones: Mapping[str, Bone]) -> list:
    """Hands found by naming conventions: a list of HandMapping."""
    kids = _children(bones)
    candidates = {}
    for n in _prefer_controls(bones):
        role, _ = role_of(n)
        if role == "hand":
            side = side_of(n)
            if side:
                candidates.setdefault(side, []).append(n)
    out = []
    for side, names in candidates.items():
        # Several "hand" bones on one side (Rigify: hand_fk, hand_ik, ...): take
        # the one with named digit descendants, preferring an FK control.
        best = None
        for n in names:
            digits = _digits_below(bones, kids, n, side)
            score = (sum(len(v) for v in digits.values()), "fk" in n.lower(), -len(n))
            if digits and (best is None or score > best[0]):
                best = (score, n, digits)
        if best is None:
            continue
        _, hand, digits = best
        forearm = _forearm_of(bones, hand, side)
        if forearm is None:
            continue
        out.append(_finish(HandMapping(side=side, forearm=forearm, hand=hand, digits=digits, source="names")))
    return out


def _segment_number(name):
    """The segment number of a digit bone: 'f_index.02.L' -> 2, 'finger2-3.L' -> 3, 'HandIndex1' -> 1."""
    low = _clean(name)
    low = conv.DIGIT_NUMBER.sub("finger", low)
    nums = re.findall(r"(\d+)", low)
    return int(nums[-1]) if nums else None


def _digits_below(bones, kids, hand, side):
    """Digit chains of a hand, by name.

    Digits are looked for below ``hand`` first; a rig whose finger controls
    hang elsewhere (Rigify's generated rig: FK controls under ORG/MCH bones)
    gets the digit bones of the same side anywhere.  A chain is ordered by
    the segment numbers in the names when they all have one, else by the tree.
    """
    below = _descendants(bones, kids, hand)
    found = _digit_chains(bones, kids, below, side)
    if not found:
        found = _digit_chains(bones, kids, list(bones), side)
    return found


def _digit_chains(bones, kids, names, side):
    by_digit = {}
    for n in names:
        if _is_helper(n) or conv.NOT_SEGMENT.search(_clean(n)):
            continue
        if conv.DUPLICATE_SUFFIX.search(n) and n[:-4] in bones:
            continue  # Blender's duplicate ("f_index.01.L.001") of a bone that exists
        role, digit = role_of(n)
        if role == "digit" and side_of(n) in (side, None if len(names) < len(bones) else side):
            by_digit.setdefault(digit, []).append(n)
    found = {}
    for digit, members in by_digit.items():
        numbers = [_segment_number(n) for n in members]
        if all(x is not None for x in numbers) and len(set(numbers)) == len(numbers):
            chain = [n for _, n in sorted(zip(numbers, members))]
        else:
            allowed = set(members)
            roots = [n for n in members if bones[n].parent not in allowed]
            roots.sort(key=lambda n: (-len(_chain_from(bones, kids, n, allowed)), n))
            chain = _chain_from(bones, kids, roots[0], allowed)
        found[digit] = chain[:SEGMENTS]
    return found


def _forearm_of(bones, hand, side):
    """The forearm: the nearest ancestor named as one, else the hand's parent."""
    p = bones[hand].parent
    seen = 0
    while p and seen < 4:
        role, _ = role_of(p)
        if role == "forearm":
            return p
        p = bones[p].parent if p in bones else ""
        seen += 1
    parent = bones[hand].parent
    if parent:
        return parent
    # Rigify generated rig: hand_fk's parent is forearm_fk; try by name.
    for n in bones:
        if role_of(n)[0] == "forearm" and side_of(n) == side:
            return n
    return None


def _finish(m):
    missing = [d for d in DIGITS if d not in m.digits]
    short = [f"{d} ({len(m.digits[d])} of {SEGMENTS} bones)" for d in DIGITS if 0 < len(m.digits.get(d, ())) < SEGMENTS]
    m.skipped = [f"{d} (no bones)" for d in missing] + short
    return m


# --- topology and geometry -------------------------------------------------------


def hands_by_topology(bones: Mapping[str, Bone], taken: Sequence[str] = ()) -> list:
    """Hands found from the tree's shape: a bone with 3+ chains of 2+ bones below it."""
    kids = _children(bones)
    out = []
    for n in bones:
        if n in taken or _is_helper(n):
            continue
        chains = _leaf_chains(bones, kids, n)
        if not 3 <= len(chains) <= 6 or not bones[n].parent:
            continue
        # A hand hangs off a longer forearm, and its digits are shorter than it.
        forearm = bones[n].parent
        f_len = _length(bones[forearm])
        lengths = [sum(_length(bones[b]) for b in ch) for ch in chains]
        if _length(bones[n]) > f_len or max(lengths) > f_len or min(lengths) < 0.05 * f_len:
            continue
        if max(lengths) > 3.0 * min(lengths):
            continue
        mapping = _classify_chains(bones, n, forearm, chains)
        if mapping:
            out.append(mapping)
    return out


def _leaf_chains(bones, kids, root):
    """Paths from ``root``'s children to each leaf below, without bones that several
    paths share (a palm bone carrying both the index and the thumb) and without a
    leading metacarpal on a path of four or more bones."""
    paths = []
    stack = [[c] for c in kids[root]]
    while stack:
        path = stack.pop()
        nxt = kids[path[-1]]
        if not nxt:
            paths.append(path)
        elif len(path) > 6:
            return []  # far too deep for a hand: a body, not fingers
        else:
            stack.extend(path + [c] for c in nxt)
    count = {}
    for p in paths:
        for b in p:
            count[b] = count.get(b, 0) + 1
    if len(paths) > 1 and any(c == len(paths) for c in count.values()):
        return []  # one bone carries every path: the hand is further down
    out = []
    for p in paths:
        p = [b for b in p if count[b] == 1]
        if len(p) >= 4:
            p = p[1:]
        if len(p) >= 2:
            out.append(p)
    return out


def _length(b):
    return float(np.linalg.norm(np.asarray(b.tail) - np.asarray(b.head)))


def _classify_chains(bones, hand, forearm, chains):
    head = np.asarray(bones[hand].head)
    tips = chains
    bases = np.array([bones[ch[0]].head for ch in tips])
    axis = np.mean([np.asarray(bones[ch[-1]].tail) - head for ch in tips], axis=0)
    axis /= np.linalg.norm(axis)
    # The thumb starts nearest the wrist along the hand's axis.
    reach = (bases - head) @ axis
    thumb_i = int(np.argmin(reach))
    others = [i for i in range(len(tips)) if i != thumb_i]
    across = np.asarray(bones[tips[thumb_i][0]].head) - head
    across -= axis * (across @ axis)
    if np.linalg.norm(across) < 1e-9:
        return None
    across /= np.linalg.norm(across)
    # Fingers in order from the thumb side across the palm.
    others.sort(key=lambda i: -float((bases[i] - head) @ across))
    digits = {"thumb": tips[thumb_i][:SEGMENTS]}
    for name, i in zip(FINGERS, others[:4] if len(others) >= 4 else others):
        digits[name] = tips[i][:SEGMENTS]
    side = side_of(hand) or ("left" if head[0] > 0 else "right")
    return _finish(HandMapping(side=side, forearm=forearm, hand=hand, digits=digits, source="topology"))


def _under_a_non_hand(bones, name):
    """Whether the nearest bone at or above ``name`` named as a limb is a foot, a leg or a part
    of the head (not an arm)."""
    seen = set()
    while name and name in bones and name not in seen:
        seen.add(name)
        low = _clean(name)
        if conv.NOT_ABOVE_A_HAND.search(low):
            return True
        if conv.ARM.search(low):
            return False
        name = bones[name].parent
    return False


def detect_hands(bones: Mapping[str, Bone]) -> list:
    """Every hand of a rig, names first, then topology for a side the names missed.

    Returns a list of HandMapping, at most one per side (bones of other sides are
    never mixed into a hand); a chain below a foot, a leg or the head is never a hand.
    """
    found = hands_by_name(bones)
    sides = {m.side for m in found}
    if len(sides) < 2:
        taken = {m.hand for m in found}
        for m in hands_by_topology(bones, taken=taken):
            if m.side in sides or _under_a_non_hand(bones, m.hand):
                continue
            if any(m.hand in f.bones() or f.hand in m.bones() for f in found):
                continue
            found.append(m)
            sides.add(m.side)
    found.sort(key=lambda m: (m.side, m.hand))
    return found
