"""Hand detection on plain bone tables: naming conventions, topology fallback, partial hands."""

import numpy as np
import pytest

from relaxed_hand_addon.rig.mapping import Bone, detect_hands, side_of

# A left hand's rest geometry (metres, armature space; the character faces -Y).
HAND = {
    "upper_arm": ((0.18, 0.03, 1.45), (0.44, 0.09, 1.45)),
    "forearm": ((0.44, 0.09, 1.45), (0.66, 0.05, 1.31)),
    "hand": ((0.66, 0.05, 1.31), (0.72, 0.04, 1.26)),
    "thumb1": ((0.67, 0.02, 1.27), (0.686, 0.002, 1.24)),
    "thumb2": ((0.686, 0.002, 1.24), (0.706, -0.006, 1.214)),
    "thumb3": ((0.706, -0.006, 1.214), (0.719, -0.01, 1.199)),
}
for _n, (_y, _reach) in {"index": (0.005, 0.0), "middle": (0.03, 0.006), "ring": (0.055, 0.0),
                         "little": (0.076, -0.012)}.items():
    x0, z0 = 0.746 + _reach, 1.248 - _reach
    pts = [(x0, _y, z0), (x0 + 0.026, _y - 0.004, z0 - 0.037), (x0 + 0.038, _y - 0.004, z0 - 0.062),
           (x0 + 0.043, _y - 0.004, z0 - 0.084)]
    for _i in range(3):
        HAND[f"{_n}{_i + 1}"] = (pts[_i], pts[_i + 1])
    HAND[f"{_n}_meta"] = ((0.69, _y, 1.29), pts[0])

PARENT = {"forearm": "upper_arm", "hand": "forearm", "thumb1": "hand", "thumb2": "thumb1", "thumb3": "thumb2"}
for _n in ("index", "middle", "ring", "little"):
    PARENT[f"{_n}_meta"] = "hand"
    PARENT[f"{_n}1"] = f"{_n}_meta"
    PARENT[f"{_n}2"] = f"{_n}1"
    PARENT[f"{_n}3"] = f"{_n}2"


def table(name_of, sides=("L", "R"), drop=(), metacarpals=True):
    bones = {}
    for side in sides:
        mirror = 1 if side == "L" else -1
        for role, (h, t) in HAND.items():
            if role in drop or (role.endswith("_meta") and not metacarpals):
                continue
            name = name_of(role, side)
            parent_role = PARENT.get(role, "")
            if parent_role.endswith("_meta") and not metacarpals:
                parent_role = "hand"
            parent = name_of(parent_role, side) if parent_role else ""
            h2 = (h[0] * mirror, h[1], h[2])
            t2 = (t[0] * mirror, t[1], t[2])
            bones[name] = Bone(name, parent, h2, t2)
    return bones


FINGER_ORDER = ["index", "middle", "ring", "little"]


def namer(arm, digit, meta, wrap):
    """A naming convention: arm = {role: name}, digit(d, i), meta(d), wrap(name, side)."""

    def name_of(role, side):
        if role in arm:
            base = arm[role]
        elif role.endswith("_meta"):
            base = meta(role[:-5])
        else:
            base = digit(role[:-1], int(role[-1]))
        return wrap(base, side)

    return name_of


RIGIFY_D = {"thumb": "thumb", "index": "f_index", "middle": "f_middle", "ring": "f_ring", "little": "f_pinky"}
CAP = {"thumb": "Thumb", "index": "Index", "middle": "Middle", "ring": "Ring", "little": "Pinky"}
LOW = {"thumb": "thumb", "index": "index", "middle": "middle", "ring": "ring", "little": "pinky"}

CONVENTIONS = {
    "rigify_metarig": (namer({"upper_arm": "upper_arm", "forearm": "forearm", "hand": "hand"},
                             lambda d, i: f"{RIGIFY_D[d]}.0{i}", lambda d: f"palm.0{FINGER_ORDER.index(d) + 1}",
                             lambda b, s: f"{b}.{s}"), True),
    "mixamo": (namer({"upper_arm": "Arm", "forearm": "ForeArm", "hand": "Hand"}, lambda d, i: f"Hand{CAP[d]}{i}",
                     None, lambda b, s: "mixamorig:" + ("Left" if s == "L" else "Right") + b), False),
    "ue5": (namer({"upper_arm": "upperarm", "forearm": "lowerarm", "hand": "hand"}, lambda d, i: f"{LOW[d]}_0{i}",
                  lambda d: f"{LOW[d]}_metacarpal", lambda b, s: f"{b}_{s.lower()}"), True),
    "ue4": (namer({"upper_arm": "upperarm", "forearm": "lowerarm", "hand": "hand"}, lambda d, i: f"{LOW[d]}_0{i}",
                  None, lambda b, s: f"{b}_{s.lower()}"), False),
    "vrm": (namer({"upper_arm": "UpperArm", "forearm": "LowerArm", "hand": "Hand"},
                  lambda d, i: f"{CAP[d] if d != 'little' else 'Little'}{i}", None,
                  lambda b, s: f"J_Bip_{s}_{b}"), False),
    "auto_rig_pro": (namer({"upper_arm": "arm_fk", "forearm": "forearm_fk", "hand": "hand_fk"},
                           lambda d, i: f"{LOW[d]}{i}", lambda d: f"{LOW[d]}1_base",
                           lambda b, s: f"c_{b}.{s.lower()}"), True),
    "mpfb": (namer({"upper_arm": "upperarm01", "forearm": "lowerarm01", "hand": "wrist"},
                   lambda d, i: f"finger{(['thumb'] + FINGER_ORDER).index(d) + 1}-{i}",
                   lambda d: f"metacarpal{FINGER_ORDER.index(d) + 1}", lambda b, s: f"{b}.{s}"), True),
    # BVH exports in the HumanIK / Motionbuilder style (CMU conversions, Rokoko, Vicon).
    "bvh": (namer({"upper_arm": "Arm", "forearm": "ForeArm", "hand": "Hand"}, lambda d, i: f"Hand{CAP[d]}{i}",
                  None, lambda b, s: ("Left" if s == "L" else "Right") + b), False),
    "daz": (namer({"upper_arm": "ShldrBend", "forearm": "ForearmBend", "hand": "Hand"},
                  lambda d, i: f"{ {'middle': 'Mid'}.get(d, CAP[d]) }{i}".replace(" ", ""),
                  lambda d: f"Carpal{FINGER_ORDER.index(d) + 1}", lambda b, s: f"{s.lower()}{b}"), True),
}


@pytest.mark.parametrize("name", list(CONVENTIONS))
def test_naming_conventions(name):
    fn, metacarpals = CONVENTIONS[name]
    hands = detect_hands(table(fn, metacarpals=metacarpals))
    assert sorted(h.side for h in hands) == ["left", "right"], [h.hand for h in hands]
    for h in hands:
        s = "L" if h.side == "left" else "R"
        assert h.source == "names"
        assert h.hand == fn("hand", s) and h.forearm == fn("forearm", s)
        assert h.digits["thumb"] == [fn(f"thumb{i}", s) for i in (1, 2, 3)]
        for f in ("index", "middle", "ring", "little"):
            assert h.digits[f] == [fn(f"{f}{i}", s) for i in (1, 2, 3)], (f, h.digits[f])
        assert h.skipped == []


def test_topology_fallback_for_unknown_names():
    hands = detect_hands(table(lambda r, s: f"bone_{abs(hash((r, s))) % 10**8}" if r else ""))
    assert sorted(h.side for h in hands) == ["left", "right"]
    for h in hands:
        assert h.source == "topology"
        assert len(h.digits) == 5 and all(len(v) == 3 for v in h.digits.values())


def test_partial_hand_maps_what_it_has():
    fn, _ = CONVENTIONS["mixamo"]
    drop = {"index3", "middle3", "ring3", "little3", "thumb1", "thumb2", "thumb3"}
    hands = detect_hands(table(fn, sides=("L",), drop=drop, metacarpals=False))
    assert len(hands) == 1
    h = hands[0]
    assert "thumb" not in h.digits and all(len(h.digits[f]) == 2 for f in ("index", "middle", "ring", "little"))
    assert "thumb (no bones)" in h.skipped and "index (2 of 3 bones)" in h.skipped


def test_cmu_bvh_hands_map_their_two_digits():
    # The CMU motion-capture skeleton: LeftForeArm > LeftHand > LeftFingerBase >
    # LeftHandIndex1, and LeftHand > LThumb; one bone per digit, a palm bone
    # that is not a DOF.
    arm = {"upper_arm": "Arm", "forearm": "ForeArm", "hand": "Hand", "index_meta": "FingerBase",
           "index1": "HandIndex1"}

    def cmu(role, side):
        if role == "thumb1":
            return f"{side}Thumb"
        return ("Left" if side == "L" else "Right") + arm[role] if role else ""

    keep = {"upper_arm", "forearm", "hand", "index_meta", "index1", "thumb1"}
    drop = [r for r in HAND if r not in keep]
    hands = detect_hands(table(cmu, drop=drop))
    assert sorted(h.side for h in hands) == ["left", "right"]
    for h in hands:
        s = "L" if h.side == "left" else "R"
        side = "Left" if s == "L" else "Right"
        assert (h.source, h.forearm, h.hand) == ("names", f"{side}ForeArm", f"{side}Hand")
        assert h.digits == {"thumb": [f"{s}Thumb"], "index": [f"{side}HandIndex1"]}
        assert "middle (no bones)" in h.skipped and "index (1 of 3 bones)" in h.skipped


def test_side_of():
    assert side_of("hand.L") == "left" and side_of("hand_r") == "right"
    assert side_of("mixamorig:LeftHandIndex1") == "left" and side_of("J_Bip_R_Hand") == "right"
    assert side_of("lForearmBend") == "left" and side_of("rThumb1") == "right"
    assert side_of("spine") is None


def _foot_and_face(bones, names):
    """Hand-shaped chains under a foot and a jaw (toes and lips): MakeHuman's default skeleton."""
    out = dict(bones)
    for side, mirror in (("L", 1), ("R", -1)):
        shift = lambda p: (p[0] * mirror, p[1], p[2] - 1.0)  # noqa: E731 - a metre lower
        for role, (h, t) in HAND.items():
            name = names(role, side)
            parent = names(PARENT.get(role, ""), side) if PARENT.get(role) else ""
            out[name] = Bone(name, parent, shift(h), shift(t))
    lips = {}
    for role, (h, t) in HAND.items():
        name = {"upper_arm": "head", "forearm": "jaw", "hand": "lips"}.get(role, f"lip_{role}")
        parent_role = PARENT.get(role, "")
        parent = {"upper_arm": "head", "forearm": "jaw", "hand": "lips"}.get(parent_role, f"lip_{parent_role}")
        lips[name] = Bone(name, parent if parent_role else "", (h[0] - 0.6, h[1], h[2] + 0.3),
                          (t[0] - 0.6, t[1], t[2] + 0.3))
    out.update(lips)
    return out


def test_named_hands_leave_feet_and_face_alone():
    fn, _ = CONVENTIONS["mpfb"]

    def feet(role, side):
        return {"upper_arm": f"upperleg01.{side}", "forearm": f"lowerleg01.{side}", "hand": f"foot.{side}"}.get(
            role, f"toe{role}.{side}") if role else ""

    bones = _foot_and_face(table(fn), feet)
    hands = detect_hands(bones)
    assert sorted(h.hand for h in hands) == ["wrist.L", "wrist.R"]


def test_at_most_one_hand_per_side_and_none_under_a_leg():
    # Names find the right hand only; topology must not add a foot, a face or a second right hand.
    fn, metacarpals = CONVENTIONS["mixamo"]
    bones = _foot_and_face(table(fn, sides=("R",), metacarpals=metacarpals), lambda r, s: (
        {"upper_arm": f"UpLeg_{s}", "forearm": f"Leg_{s}", "hand": f"Foot_{s}"}.get(r, f"Toe_{r}_{s}") if r else ""))
    hands = detect_hands(bones)
    assert [h.hand for h in hands] == ["mixamorig:RightHand"]


def test_a_rig_in_centimetres_is_refused_with_the_factor():
    from relaxed_hand_addon.rig.measure import UnitsError, measure

    fn, metacarpals = CONVENTIONS["bvh"]
    cm = {n: Bone(b.name, b.parent, tuple(100 * x for x in b.head), tuple(100 * x for x in b.tail))
          for n, b in table(fn, metacarpals=metacarpals).items()}
    mapping = [h for h in detect_hands(cm) if h.side == "left"][0]
    with pytest.raises(UnitsError, match="'LeftHand' is [0-9.]+ m from wrist to knuckles, about 100 times a human hand") as err:
        measure(cm, mapping, 1.0)
    assert err.value.factor == 100
    assert measure(cm, mapping, 0.01).geometry.palm_length == pytest.approx(
        measure(table(fn, metacarpals=metacarpals), mapping, 1.0).geometry.palm_length)


def test_offset_helper_joints_are_not_segments():
    # MocapNET BVH: __lthumb (an offset joint) > lthumb > finger1-2.l > finger1-3.l.
    fn, metacarpals = CONVENTIONS["mpfb"]
    bones = table(fn, sides=("L",), metacarpals=metacarpals)
    renamed = {"thumb1": "lthumb", "thumb2": "finger1-2.l", "thumb3": "finger1-3.l"}
    out = {}
    for n, b in bones.items():
        new = {fn(r, "L"): v for r, v in renamed.items()}.get(n, n)
        parent = {fn(r, "L"): v for r, v in renamed.items()}.get(b.parent, b.parent)
        out[new] = Bone(new, parent, b.head, b.tail)
    first = out["lthumb"]
    out["__lthumb"] = Bone("__lthumb", first.parent, first.head, first.head[:2] + (first.head[2] + 1e-4,))
    out["lthumb"] = Bone("lthumb", "__lthumb", first.head, first.tail)
    out["lthumb_roll"] = Bone("lthumb_roll", "lthumb", first.head, first.tail)
    hands = detect_hands(out)
    assert len(hands) == 1
    assert hands[0].digits["thumb"] == ["lthumb", "finger1-2.l", "finger1-3.l"]
    assert not any("thumb" in s for s in hands[0].skipped)


def test_an_imported_leaf_bone_is_judged_against_the_hand():
    """glTF's bone heuristic makes a Mixamo fingertip 830 times its joint spacing: the
    fingertip is measured from the hand's proportions and a note names the bone."""
    from relaxed_hand_addon.rig.measure import measure

    fn, metacarpals = CONVENTIONS["mixamo"]
    bones = table(fn, sides=("L",), metacarpals=metacarpals)
    mapping = detect_hands(bones)[0]
    normal = measure(bones, mapping, 1.0)
    tip = mapping.digits["index"][-1]
    b = bones[tip]
    long_tail = tuple(np.add(b.head, 830 * np.subtract(b.tail, b.head)))
    bones[tip] = Bone(b.name, b.parent, b.head, long_tail)
    leafy = measure(bones, mapping, 1.0)
    assert len(leafy.notes) == 1 and repr(tip) in leafy.notes[0] and "830 times" not in leafy.notes[0]
    L_normal, L_leafy = normal.geometry.fingers["index"].lengths, leafy.geometry.fingers["index"].lengths
    assert L_leafy[:2] == pytest.approx(L_normal[:2]) and 0.4 * L_normal[2] < L_leafy[2] < 2.5 * L_normal[2]
    assert normal.notes == []
    # A tail that does not sit on the next joint does not change a segment (joint spacing).
    mid = mapping.digits["index"][1]
    m = bones[mid]
    bones[mid] = Bone(m.name, m.parent, m.head, tuple(np.add(m.head, 5 * np.subtract(m.tail, m.head))))
    assert measure(bones, mapping, 1.0).geometry.fingers["index"].lengths[1] == pytest.approx(L_normal[1])
