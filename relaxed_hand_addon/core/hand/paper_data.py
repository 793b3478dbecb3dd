"""Every number taken from the literature, in one cited table.

Sources
-------
[NS06]  M. Neff, H.-P. Seidel, "Modeling Relaxed Hand Shape for Character
        Animation", AMDO 2006.  Table 1 (relaxation times), Table 2 (rest angles
        and deviations, the "Appendix"), section 3.1 (calibration orientations).
[AAOS]  American Academy of Orthopaedic Surgeons, "Joint Motion: Method of
        Measuring and Recording" (1965), as tabulated by Greene & Heckman, "The
        Clinical Measurement of Joint Motion", AAOS 1994: average active ranges of
        motion of the wrist, thumb and fingers.
[BAG92] B. Buchholz, T. J. Armstrong, S. A. Goldstein, "Anthropometric data for
        describing the kinematics of the human hand", Ergonomics 35(3), 1992:
        segment lengths as fractions of hand length.
[deL96] P. de Leva, "Adjustments to Zatsiorsky-Seluyanov's segment inertia
        parameters", J. Biomechanics 29(9), 1996: hand mass 0.61 % of body mass.
[Dem55] W. T. Dempster, "Space requirements of the seated operator", WADC TR
        55-159, 1955: segment tissue density about 1.1 g/cm^3.

Beyond the paper (the physiological passive model; tags as in the shared
reference notes "passive-hand-biomechanics": P primary source, S secondary
transcription, D recomputed from the authors' data):
[Knu00] J. S. Knutson, K. L. Kilgore, J. M. Mansour, P. E. Crago, "Intrinsic
        and extrinsic contributions to the passive moment at the
        metacarpophalangeal joint", J Biomech 33(12):1675-1681, 2000 (S): index
        MCP passive moment, median of 8 subjects.
[Tsa23] Tsakonas et al. 2023, free-release tests of relaxed fingers, linear
        K-B-I fit per segment (D): mid-range stiffness.
[Bar18] Barry, Murray & Kamper, J Biomech 77:206-210, 2018 (S): thumb MCP
        stiffness = index MCP, thumb IP = index PIP.
[Su05]  Su, Chou, Yang, Lin & An, Clin Biomech 20:491-497, 2005 (P abstract):
        tenodesis, relaxed finger flexion against wrist angle, 50 adults.
[For12] Formica et al., J Neurophysiol 108:1158-1166, 2012 (S values, P
        abstract): wrist stiffness about neutral (for comparison only).

Beyond the paper (tension, :mod:`..physics.muscles`; how the held hand's stiffness rises, not
numbers: what tension 1 is, is defined there by the sag it allows):
[Hop13] H. Hoppner, J. McIntyre, P. van der Smagt, "Task dependency of grip stiffness",
        PLoS ONE 8(12):e80889, 2013 (P abstract): grip stiffness rises linearly with grip
        force, on a force-stiffness line through the origin (muscle and tendon stiffness grow
        about linearly with muscle force).
[BM90]  J. D. Becker, C. D. Mote, "Identification of a frequency response model of joint
        rotation", J Biomech Eng 112(1):1-8, 1990 (P abstract): index MCP abduction; the
        joint's stiffness and damping both rise significantly with isometric contraction.
[HTK15] M. W. R. Holmes, J. Tat, P. J. Keir, "Neuromechanical control of the forearm muscles
        during gripping with sudden flexion and extension wrist perturbations", Comput Methods
        Biomech Biomed Engin 18(16):1826-1834, 2015 (P abstract): from no grip to a 10 % MVC
        grip, forearm co-contraction rose and wrist stiffness with it by 36 % (for scale).

Beyond the paper (contact, :mod:`..contact`):
[DG12]  S. Derler, L.-C. Gerhardt, "Tribology of skin: review and analysis of experimental
        results for the friction coefficient of human skin", Tribology Letters 45:1-27, 2012
        (P abstract, S values): skin on textiles, wood and polymers, dry about 0.2-0.8, moist
        or occluded skin up to 1 and more.

Values are in degrees and seconds here, as printed in the sources; the code
converts to radians where it uses them.
"""

# [NS06] Table 2: rest angle ("Angle", the set point without gravity) and the
# deviation from it observed in the DOF's calibration orientation.  ``None``
# deviation = "N/A" in the paper: the DOF was not tuned.
TABLE2_DEG = {
    "thumb_cmc_abduction": (42.0, -2.0),
    "thumb_cmc_flexion": (28.0, +6.0),
    "thumb_mcp_flexion": (36.0, +2.0),
    "thumb_ip_flexion": (24.0, +2.0),
    "index_mcp_abduction": (1.0, None),
    "index_mcp_flexion": (40.0, -21.0),
    "index_pip_flexion": (50.0, -30.0),
    "index_dip_flexion": (35.0, -34.0),
    "middle_mcp_abduction": (0.0, None),
    "middle_mcp_flexion": (42.0, -21.0),
    "middle_pip_flexion": (50.0, -25.0),
    "middle_dip_flexion": (38.0, -35.0),
    "ring_mcp_abduction": (-1.5, None),
    "ring_mcp_flexion": (42.0, -21.0),
    "ring_pip_flexion": (50.0, -25.0),
    "ring_dip_flexion": (38.0, -35.0),
    "little_mcp_abduction": (-6.0, None),
    "little_mcp_flexion": (29.0, -14.0),
    "little_pip_flexion": (42.0, -24.0),
    "little_dip_flexion": (40.0, -28.0),
    "wrist_deviation": (0.0, +29.0),  # "Wrist Side"
    "wrist_flexion": (0.0, +22.0),  # "Wrist Forward"
}

# Thumb CMC axial rotation is not in Table 2 (not tuned, [NS06] 3.1).
UNTUNED_REST_DEG = {"thumb_cmc_rotation": 0.0}

# [NS06] 3.1: the three calibration orientations, as (inclination, rotation) of
# the forearm in degrees (docs/conventions.md, right hand; a left
# hand uses -rotation).  "hanging": hand straight down; "palm_down": forearm
# horizontal, palm down; "thumb_up": forearm horizontal, palm vertical, thumb up.
CALIBRATION_ORIENTATIONS_DEG = {
    "hanging": (-90.0, 0.0),
    "palm_down": (0.0, 0.0),
    "thumb_up": (0.0, 90.0),
}

# [NS06] 3.1: which DOFs are tuned in which orientation.
TUNED_IN = {
    "hanging": tuple(
        f"{f}_{j}_flexion" for f in ("index", "middle", "ring", "little") for j in ("mcp", "pip", "dip")
    ),
    "palm_down": ("wrist_flexion", "thumb_cmc_flexion"),
    "thumb_up": ("wrist_deviation", "thumb_cmc_abduction", "thumb_mcp_flexion", "thumb_ip_flexion"),
}

# [NS06] Table 1: mean time to relaxed pose and its standard deviation (s).
TABLE1_RELAXATION_S = {
    "wrist_flexion": (0.48, 0.06),  # "Wrist Y"
    "wrist_deviation": (0.41, 0.06),  # "Wrist Z"
    "fingers": (0.38, 0.13),
}

# [NS06] 3.1: damping was found as 5-7 x stiffness *in SD/Fast's units*.  Kept
# for reference only: the factors used here are fitted to Table 1 (tuning.py).
PAPER_DAMPING_FACTOR_RANGE = (5.0, 7.0)

# [AAOS] active ranges of motion, (low, high) in degrees, in this project's sign
# conventions (flexion +, ulnar deviation +, abduction toward the thumb +).
# Wrist: flexion 80, extension 70, radial 20, ulnar 30.  Finger MCP: flexion
# 90, hyperextension 45; PIP 0-100; DIP: flexion 90, hyperextension 10; MCP
# abduction about 20 either way.  Thumb: MCP 0-50, IP flexion 80 with 20
# hyperextension, CMC abduction 0-70.  AAOS gives CMC flexion 15 / extension 20
# about its own axes; our "CMC flexion" is the paper's palmar ("downward")
# swing of the metacarpal, so its range (-20..50) spans AAOS palmar abduction
# (0-70 from a neutral 20 degrees forward).  CMC axial rotation (opposition) is
# bounded at +-25 degrees, the pronation measured during opposition by
# Cooney et al. 1981 (J Bone Joint Surg 63-A).
JOINT_RANGES_DEG = {
    "wrist_flexion": (-70.0, 80.0),
    "wrist_deviation": (-20.0, 30.0),
    "thumb_cmc_abduction": (0.0, 70.0),
    "thumb_cmc_flexion": (-20.0, 50.0),
    "thumb_cmc_rotation": (-25.0, 25.0),
    "thumb_mcp_flexion": (0.0, 50.0),
    "thumb_ip_flexion": (-20.0, 80.0),
    "mcp_flexion": (-45.0, 90.0),
    "mcp_abduction": (-20.0, 20.0),
    "pip_flexion": (0.0, 100.0),
    "dip_flexion": (-10.0, 90.0),
}

# [BAG92] Table 2: segment lengths / hand length (wrist crease to the tip of
# the middle finger).  Order: metacarpal, proximal, middle, distal phalanx; the
# thumb has metacarpal, proximal and distal only.
SEGMENT_LENGTH_RATIOS = {
    "thumb": (0.251, 0.196, 0.158),
    "index": (0.374, 0.265, 0.143, 0.097),
    "middle": (0.373, 0.277, 0.170, 0.108),
    "ring": (0.336, 0.259, 0.165, 0.107),
    "little": (0.295, 0.206, 0.117, 0.093),
}

# Adult hand length (m) and hand breadth / hand length, 50th percentile adult
# (ANSUR II 2012 pooled means: hand length 189 mm, breadth 86 mm).
DEFAULT_HAND_LENGTH_M = 0.189
HAND_BREADTH_RATIO = 0.455

# [deL96] hand mass fraction of body mass, and a reference body mass (kg).
HAND_MASS_FRACTION = 0.0061
REFERENCE_BODY_MASS_KG = 73.0

# [Dem55] hand tissue density (kg/m^3).
TISSUE_DENSITY_KG_M3 = 1100.0

GRAVITY_M_S2 = 9.81

# --- beyond the paper: the physiological passive model ---------------------------

# [Knu00] index MCP passive moment in N cm and degrees (wrist flexion psi, degrees):
#   M = A1 (exp(-k1 (th - th1)) - 1) - A2 (exp(k2 (th - th2)) - 1)
#     + A3 (exp(-k3 (th - th3)) - 1) - A4 (exp(k4 (th - th4)) - 1),
#   th3 = B3 psi + phi3, th4 = B4 psi + phi4; measured over MCP -45..90 degrees.
KNUTSON2000_MCP = {
    "A1": 1.4, "k1": 0.068, "th1": -18.0, "A2": 1.6, "k2": 0.092, "th2": 79.4,
    "A3": 1.2, "k3": 0.042, "B3": -0.8, "phi3": 10.9, "A4": 0.8, "k4": 0.054, "B4": -0.3, "phi4": 40.9,
}
KNUTSON2000_RANGE_DEG = (-45.0, 90.0)

# [Tsa23] mid-range passive stiffness, N m/rad: MCP, PIP, DIP flexion and MCP abduction.
TSAKONAS2023_STIFFNESS = {
    "index": (0.0366, 0.0144, 0.0029, 0.115),
    "middle": (0.0383, 0.0178, 0.0031, 0.122),
    "ring": (0.0261, 0.0130, 0.0028, 0.0997),
    "little": (0.0127, 0.0050, 0.0017, 0.0369),
}

# [Bar18] the thumb's phalangeal joints take the index finger's measured stiffness.
BARRY2018_THUMB_AS_INDEX = {"thumb_mcp_flexion": "index_mcp_flexion", "thumb_ip_flexion": "index_pip_flexion"}

# [Su05] degrees of finger flexion per degree of wrist extension (wrist 60 deg flexion ->
# 60 deg extension: MCP 27 -> 63, PIP 19 -> 70, DIP 12 -> 31 degrees).
SU2005_TENODESIS_SLOPES = {"mcp": 0.30, "pip": 0.43, "dip": 0.16}

# [HTK15] wrist stiffness at a 10 % MVC grip over no grip (a relative figure, for scale).
HOLMES2015_WRIST_STIFFNESS_RISE_AT_10PCT_GRIP = 0.36

# [For12] wrist stiffness about neutral (+-17 deg), N m/rad, measured gripping a handle.
FORMICA2012_WRIST_STIFFNESS = {"flexion": 0.554, "extension": 1.021, "radial": 1.71, "ulnar": 1.245}

# [DG12] Coulomb friction of the hand's skin on what it rests on: the upper end of dry skin, which
# moist skin exceeds (and what MuJoCo gave every contact before it was set: lower, a hand set
# down inside a table diverged).
SKIN_FRICTION = 1.0
