"""Naming conventions of rig families, as data: what detection reads from a bone's name.

Every rule here is a table row, not a branch of code: to teach detection a new
rig family, add its words or patterns below (and an example to
``RIG_FAMILIES``, which the tests detect).  :mod:`.mapping` applies the tables
in this order: strip a namespace (``mixamorig:``), find the side, clean the
name (side markers and family prefixes off), skip helper bones, then read the
role (digit, metacarpal, forearm, hand) and a digit's segment number.
"""

import re

# Rig families and a typical left-hand chain of each (forearm, hand, index proximal), the
# examples the tests detect; the tables below are what makes each of them readable.
RIG_FAMILIES = {
    "Rigify metarig": ("forearm.L", "hand.L", "f_index.01.L"),
    "Rigify generated rig (FK controls)": ("forearm_fk.L", "hand_fk.L", "f_index.01.L"),
    "Mixamo": ("mixamorig:LeftForeArm", "mixamorig:LeftHand", "mixamorig:LeftHandIndex1"),
    "Unreal Mannequin UE4/UE5": ("lowerarm_l", "hand_l", "index_01_l"),
    "VRM / VRoid": ("J_Bip_L_LowerArm", "J_Bip_L_Hand", "J_Bip_L_Index1"),
    "Auto-Rig Pro": ("c_forearm_fk.l", "c_hand_fk.l", "c_index1.l"),
    "MakeHuman / MPFB": ("lowerarm02.L", "wrist.L", "finger2-1.L"),
    "Daz Genesis": ("lForearmBend", "lHand", "lIndex1"),
    "HumanIK-style BVH": ("LeftForeArm", "LeftHand", "LeftHandIndex1"),
    "CMU BVH": ("LeftForeArm", "LeftHand", "LeftFingerBase"),
}

# A namespace before the last colon is not part of the name ("mixamorig:LeftHand").
NAMESPACE_SEPARATOR = ":"

# Daz: a lower-case l/r glued to a capitalised word ("lHand", "rForearmBend"); case-sensitive.
GLUED_SIDE = re.compile(r"^([lr])(?=[A-Z])")
GLUED_SIDE_NAMES = {"l": "left", "r": "right"}

# Side markers, tried in order on the name without its namespace.
SIDE_PATTERNS = (
    (re.compile(r"(^|[^a-z])(left)([^a-z]|$)|left(?=[a-z])", re.I), "left"),
    (re.compile(r"(^|[^a-z])(right)([^a-z]|$)|right(?=[a-z])", re.I), "right"),
    (re.compile(r"[._\- ]l$|^l[._\-]|_l_|\.l\.|j_bip_l_|[._\-]l[._\-]", re.I), "left"),
    (re.compile(r"[._\- ]r$|^r[._\-]|_r_|\.r\.|j_bip_r_|[._\-]r[._\-]", re.I), "right"),
)

# Cleaning a lower-cased name before its role is read: side markers and family prefixes off.
NAME_CLEANUPS = (
    (re.compile(r"j_bip_[lr]_"), ""),  # VRM
    (re.compile(r"(left|right)"), ""),
    (re.compile(r"([._\- ])[lr]$"), ""),
    (re.compile(r"^[lr][._\-]"), ""),
    (re.compile(r"_[lr]_"), "_"),
    (re.compile(r"^c_"), ""),  # Auto-Rig Pro controls
)

# Prefixes of helper bones that an animator never poses (Rigify DEF/ORG/MCH, Auto-Rig Pro's
# deform copies, IK targets; MocapNET BVH's "__" offset joints, as "__lthumb" above "lthumb");
# their control twins are preferred.
HELPER_PREFIX = re.compile(r"^((def|org|mch|vis|tgt|ik|tweak)[-_.]|__)", re.I)

# Digit words, per digit, tried in this order.  A word matches where no letter follows it
# ("index1", "f_index.01") or at the start of the name ("indexfinger"); a word marked whole
# matches only where no letter follows ("mid1", not "midriff").
DIGIT_WORDS = (
    ("thumb", (("thumb", False), ("pollex", False), ("finger1", False), ("finger_1", False), ("finger0", False))),
    ("index", (("index", False), ("pointer", False), ("finger2", False), ("finger_2", False))),
    ("middle", (("middle", False), ("mid", True), ("finger3", False), ("finger_3", False))),
    ("ring", (("ring", False), ("finger4", False), ("finger_4", False))),
    ("little", (("pinky", False), ("little", False), ("small", False), ("finger5", False), ("finger_5", False))),
)

# A metacarpal (palm bone) of a finger; a thumb's first bone is its metacarpal segment anyway.
METACARPAL = re.compile(r"metacarpal|carpal|palm|_base|base$|fingerbase", re.I)

# Roles other than digits: (role, pattern, pattern that vetoes it).
LIMB_ROLES = (
    ("forearm", re.compile(r"fore_?arm|lower_?arm|lowerarm|elbow|forearmtwist|forearmbend"), None),
    ("hand", re.compile(r"(^|[^a-z])hand([^a-z]|$)|^hand|wrist"), re.compile(r"ik|pole|target")),
)

# Digit-named bones that are not the digit's own segments (controls, helpers, tips).
NOT_SEGMENT = re.compile(
    r"master|tweak|(^|[^a-z])ik|pole|target|drv|driver|end$|_end|end ?site|tip|nub|null|socket|helper|twist|"
    r"(^|[^a-z])roll", re.I)

# The number in a digit's name that is not its segment (MPFB "finger2-3": digit 2, segment 3).
DIGIT_NUMBER = re.compile(r"finger\d")

# Blender's duplicate name of a bone that exists ("f_index.01.L.001").
DUPLICATE_SUFFIX = re.compile(r"\.\d{3}$")

# Bones a hand never hangs below: a chain whose nearest named limb above it is one of these is
# a foot's toes or the face's lips, not fingers (MakeHuman's default skeleton has both),
# whatever its shape.  A bone named as part of an arm ends the search.
NOT_ABOVE_A_HAND = re.compile(
    r"foot|toe|ankle|leg|thigh|shin|calf|knee|head|neck|jaw|lip|tongue|teeth|eye|brow|cheek|"
    r"face|nose|ear(?![a-z])|chin|mouth", re.I)
ARM = re.compile(r"arm|shoulder|clavicle|collar|elbow|wrist|hand", re.I)
