"""The 23 degrees of freedom of the hand: names, order, groups, ranges, rest angles."""

import math

from . import paper_data

FINGERS = ("index", "middle", "ring", "little")

DOF_NAMES = (
    "wrist_flexion",
    "wrist_deviation",
    "thumb_cmc_abduction",
    "thumb_cmc_flexion",
    "thumb_cmc_rotation",
    "thumb_mcp_flexion",
    "thumb_ip_flexion",
) + tuple(
    f"{finger}_{dof}" for finger in FINGERS for dof in ("mcp_flexion", "mcp_abduction", "pip_flexion", "dip_flexion")
)

N_DOF = len(DOF_NAMES)
DOF_INDEX = {name: i for i, name in enumerate(DOF_NAMES)}

# Stiffness / damping groups: the paper's damping factors are one per wrist DOF
# and one for thumb and fingers; the user's stiffness scale is per group.
GROUPS = ("wrist", "thumb", "fingers")


def dof_group(name):
    """'wrist', 'thumb' or 'fingers' for a DOF name."""
    return name.split("_", 1)[0] if name.startswith(("wrist", "thumb")) else "fingers"


def damping_group(name):
    """The damping-factor group of a DOF: its own name for the wrist DOFs, else 'hand'."""
    return name if name.startswith("wrist") else "hand"


DAMPING_GROUPS = ("wrist_flexion", "wrist_deviation", "hand")


def _range_key(name):
    if name.startswith(("wrist", "thumb")):
        return name
    return name.split("_", 1)[1]


def joint_range(name):
    """(low, high) range of motion of a DOF in radians ([AAOS], see paper_data)."""
    lo, hi = paper_data.JOINT_RANGES_DEG[_range_key(name)]
    return math.radians(lo), math.radians(hi)


def joint_ranges():
    """List of (low, high) radians for all DOFs in DOF_NAMES order."""
    return [joint_range(n) for n in DOF_NAMES]


def default_rest_angles():
    """The paper's rest pose (Table 2 "Angle"), radians, DOF_NAMES order."""
    out = []
    for n in DOF_NAMES:
        if n in paper_data.TABLE2_DEG:
            out.append(math.radians(paper_data.TABLE2_DEG[n][0]))
        else:
            out.append(math.radians(paper_data.UNTUNED_REST_DEG[n]))
    return out


def default_deviations():
    """Table 2 "Deviation" in radians (None for untuned DOFs), DOF_NAMES order."""
    out = []
    for n in DOF_NAMES:
        dev = paper_data.TABLE2_DEG.get(n, (0.0, None))[1]
        out.append(None if dev is None else math.radians(dev))
    return out


def calibration_of(name):
    """The calibration orientation key a DOF is tuned in, or None if untuned."""
    for key, names in paper_data.TUNED_IN.items():
        if name in names:
            return key
    return None
