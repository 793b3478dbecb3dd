"""Hand geometry + PD parameters -> MJCF text and a compiled MuJoCo model.

One body per segment (palm, thumb metacarpal/proximal/distal, and proximal,
middle, distal phalanx of each finger), one hinge joint per DOF named as in
``DOF_NAMES``; each body frame has x along its segment and z on its dorsal
side, so flexion is always +y.  Joint ``stiffness``/``springref``/``damping``
are exactly the PD terms of the paper's eq. 1; the physiological law is a set
of polynomial tendon springs instead (see physics/passive.py).  Self-contact is off: the
paper's model has none and the joint limits keep fingers apart.
"""

from dataclasses import dataclass

import mujoco
import numpy as np

from . import paper_data
from .dofs import DOF_NAMES, FINGERS, N_DOF, joint_ranges
from ..errors import GeometryError
from .geometry import validate
from ..rotations import axis_angle_matrix, matrix_to_quat, orthonormal_frame

# s.  The fixed internal step.  Measured on the default hand against the same runs at 0.25 ms
# (benchmarks/timestep.py): 2 ms keeps every angle within 0.1 degree on a brisk gesture, 0.3 on
# the same at three times the speed and 0.7 through a 90-degree flick (1 ms: 0.04 / 0.11 / 0.28),
# relaxation times within 0.003 s of those at 1 ms, and a finger resting on its limit 0.02
# degree past it; the stiffest mode (a finger at its stiffened range end) has omega * dt = 1.0,
# half the explicit bound, with the joints' damping implicit on top (Euler).  Half the steps of 1 ms
# is half the cost of every dynamic run; the error it adds is of the order of that of interpolating the
# forearm between frames (docs/blender-guide.md: the two live modes).
TIMESTEP = 0.002

LIMIT_MODES = ("mujoco", "penalty")

# MuJoCo joint limits: the stiffest constraint the step allows (time
# constant 2 dt, critically damped) and near-rigid impedance, so a finger
# resting on its limit under gravity overshoots it by under 0.1 degree.
LIMIT_SOLREF = (2 * TIMESTEP, 1.0)
LIMIT_SOLIMP = (0.99, 0.999, 0.0001, 0.5, 2.0)

# The "drive" body that carries the hand in dynamic runs: heavy enough that the
# hand's reaction does not disturb the prescribed motion (ratio ~1e-5) and
# spherical so its own gyroscopic terms vanish.
DRIVE_MASS = 1.0e4
DRIVE_INERTIA = 1.0e2
# Tracking bandwidth of the drive (rad/s): critically damped, well inside the
# step's stability (omega * dt = 0.6 at 2 ms, its damping implicit) and far above arm motion.
DRIVE_BANDWIDTH = 300.0
# The drive's six servos, in the order of their controls: translation then rotation, each
# along the target frame's axes.
DRIVE_ACTUATORS = ("drive_x", "drive_y", "drive_z", "drive_rx", "drive_ry", "drive_rz")

# Body of each DOF, in the order MuJoCo applies joints within a body.
BODY_JOINTS = {
    "palm": ("wrist_flexion", "wrist_deviation"),
    "thumb_metacarpal": ("thumb_cmc_abduction", "thumb_cmc_flexion", "thumb_cmc_rotation"),
    "thumb_proximal": ("thumb_mcp_flexion",),
    "thumb_distal": ("thumb_ip_flexion",),
}
for _f in FINGERS:
    # Abduction before flexion: the flexion axis turns with the spread finger.
    BODY_JOINTS[f"{_f}_proximal"] = (f"{_f}_mcp_abduction", f"{_f}_mcp_flexion")
    BODY_JOINTS[f"{_f}_middle"] = (f"{_f}_pip_flexion",)
    BODY_JOINTS[f"{_f}_distal"] = (f"{_f}_dip_flexion",)


def _fmt(v):
    return " ".join(f"{float(x):.9g}" for x in np.ravel(v))


def joint_axes(side):
    """Hinge axis of every DOF in its body's frame, for the given side."""
    s = 1.0 if side == "right" else -1.0
    axes = {
        "wrist_flexion": (0, 1, 0),
        "wrist_deviation": (0, 0, -s),  # positive toward the little finger
        "thumb_cmc_abduction": (0, 0, s),  # positive away from the index, in the palm plane
        "thumb_cmc_flexion": (0, 1, 0),  # positive toward the palm
        "thumb_cmc_rotation": (s, 0, 0),  # positive turns the thumb nail dorsally
        "thumb_mcp_flexion": (0, 1, 0),
        "thumb_ip_flexion": (0, 1, 0),
    }
    for f in FINGERS:
        axes[f"{f}_mcp_abduction"] = (0, 0, s)  # positive toward the thumb
        for j in ("mcp", "pip", "dip"):
            axes[f"{f}_{j}_flexion"] = (0, 1, 0)
    return axes


def _rounded(v):
    """``v`` as the MJCF writes it (9 significant digits), so that what is read off the layout
    is what MuJoCo compiles."""
    return tuple(float(f"{float(x):.9g}") for x in np.ravel(v))


@dataclass(frozen=True)
class Body:
    """One body of the hand's tree, with its numbers as the MJCF writes them."""

    name: str
    parent: int  # index of the parent in the layout, -1 for the forearm (on the world)
    pos: tuple  # (3,) in the parent's frame
    quat: tuple  # (4,) w x y z in the parent's frame (as written, before MuJoCo normalises it), or None
    joints: tuple  # its DOF names, in the order MuJoCo applies them
    geom: tuple  # ("capsule", length, radius) along +x, ("box", centre, half sizes), or None
    tip: float = None  # x of the fingertip site (distal segments)


def body_layout(g):
    """The hand's bodies in MuJoCo's order (the MJCF's, depth first): the forearm, the palm,
    fingers 2-5 and the thumb.  One description for :func:`build_mjcf` and for the statics tree
    (:meth:`..physics.tree.Tree.from_layout`, which needs no compiled model)."""
    dorsal = np.array([0.0, 0.0, 1.0])
    s = g.thumb_sign
    bodies = [Body("forearm", -1, (0.0, 0.0, 0.0), None, (), None)]
    ys = [g.fingers[f].mcp[1] for f in FINGERS]
    palm_center = (g.palm_length / 2, (max(ys) + min(ys)) / 2, 0.0)
    palm_half = (g.palm_length / 2, g.palm_breadth / 2, g.palm_thickness / 2)
    bodies.append(Body("palm", 0, (0.0, 0.0, 0.0), None, BODY_JOINTS["palm"],
                       ("box", _rounded(palm_center), _rounded(palm_half))))

    def chain(names, base_pos, base_quat, second_quat, lengths, radii):
        parent = 1
        for k, name in enumerate(names):
            pos = _rounded(base_pos) if k == 0 else (_rounded([lengths[k - 1]])[0], 0.0, 0.0)
            quat = _rounded(base_quat) if k == 0 else (_rounded(second_quat) if k == 1 and second_quat is not None
                                                        else None)
            L, r = _rounded([lengths[k], radii[k]])
            bodies.append(Body(name, parent, pos, quat, BODY_JOINTS[name], ("capsule", L, r),
                               tip=L if k == len(names) - 1 else None))
            parent = len(bodies) - 1

    # Thumb: the phalanges turn about their axis by the nail angle, so their
    # flexion (+y of their frames) curls across the palm.
    tg = g.thumb
    frames = [orthonormal_frame(g.fingers[f].direction, dorsal) for f in FINGERS]
    frames += [orthonormal_frame(tg.direction, dorsal), axis_angle_matrix((1, 0, 0), -s * tg.nail_angle)]
    quats = matrix_to_quat(np.array(frames))  # in one call: numpy's per-call cost is most of one
    for f, quat in zip(FINGERS, quats):
        fg = g.fingers[f]
        chain((f"{f}_proximal", f"{f}_middle", f"{f}_distal"), fg.mcp, quat, None, fg.lengths, fg.radii)
    chain(("thumb_metacarpal", "thumb_proximal", "thumb_distal"), tg.cmc, quats[-2], quats[-1], tg.lengths, tg.radii)
    return bodies


def build_mjcf(geometry, set_points, stiffness, damping, limit_mode="mujoco", forearm="fixed", ranges=None,
               springs=None, muscles=None, colliders=(), skin=None):
    """MJCF text of the hand.

    ``forearm="fixed"``: the forearm is the world frame (statics, tuning: gravity
    is turned instead of the arm).  ``forearm="free"``: a heavy free "drive"
    body carries the hand so that the arm's accelerations reach it.  ``forearm="mocap"``: the
    forearm is a mocap body (mocap 0), moved without inertia: the kinematic rest on colliders
    (:mod:`..contact.rest`), where the arm's accelerations must not reach the hand.
    ``springs``: the physiological passive law (:class:`..physics.passive.PassiveSprings`)
    as tendon springs; the joints then carry no spring of their own but the law's first
    (linear, about the rest angle) where tenodesis couples nothing.
    ``muscles``: the active muscles' stiffness at tension 1 (23,) (:mod:`..physics.muscles`),
    for a free forearm: two actuators per DOF after the drive's (see :func:`_muscle_actuators`).
    ``colliders``: :class:`..contact.Collider` s for a free forearm, each a mocap body after the
    drive's target (mocap 1, 2, ...) that the hand's capsules and palm collide with (contact on,
    the hand's geoms colliding with the colliders only, as stiff as the joints' limits).
    ``skin``: with colliders, the hand's collision shapes sized from its skin
    (:class:`..contact.shapes.ContactShapes`): massless geoms of their own that collide instead
    of the model's (whose masses and inertias stay).
    """
    validate(geometry)
    if (muscles is not None or colliders) and forearm not in ("free", "mocap"):
        raise ValueError("muscles and colliders need a free (driven) or a mocap forearm")
    if limit_mode not in LIMIT_MODES:
        raise ValueError(f"limit_mode must be one of {LIMIT_MODES}, not {limit_mode!r}")
    set_points = np.asarray(set_points, dtype=float)
    stiffness = np.asarray(stiffness, dtype=float)
    damping = np.asarray(damping, dtype=float)
    for name, arr in (("set points", set_points), ("stiffness", stiffness), ("damping", damping)):
        if arr.shape != (N_DOF,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be {N_DOF} finite numbers")
    if np.any(stiffness < 0) or np.any(damping < 0):
        raise ValueError("stiffness and damping must be non-negative")
    ranges = joint_ranges() if ranges is None else ranges
    g = geometry
    axes = joint_axes(g.side)
    idx = {n: i for i, n in enumerate(DOF_NAMES)}

    joint_stiffness, joint_ref = (stiffness, set_points) if springs is None else springs.joint_springs()
    # The passive law's joint springs at full precision, as its tendons: its statics equal MuJoCo's
    # torques to rounding (9 digits of the rest angle are 1e-7 of a small stretch).
    spring = "{:.9g}".format if springs is None else (lambda v: repr(float(v)))

    def joint(name):
        i = idx[name]
        lo, hi = ranges[i]
        limited = "true" if limit_mode == "mujoco" else "false"
        return (
            f'<joint name="{name}" axis="{_fmt(axes[name])}" range="{lo:.9g} {hi:.9g}" limited="{limited}" '
            f'stiffness="{spring(joint_stiffness[i])}" springref="{spring(joint_ref[i])}" damping="{damping[i]:.9g}"/>'
        )

    bodies = body_layout(g)
    children = {}
    for i, b in enumerate(bodies):
        children.setdefault(b.parent, []).append(i)

    sized = skin is not None and bool(colliders)
    # With the skin's shapes the model's geoms only weigh; the skin's collide, weightless.
    weigh = ' contype="0"' if sized else ""

    def geom(b):
        if b.geom is None:
            return []
        kind, *size = b.geom
        if kind == "capsule":
            length, radius = size
            lines = [f'<geom name="{b.name}" class="segment"{weigh} fromto="0 0 0 {length:.9g} 0 0" size="{radius:.9g}"/>']
            if sized:
                lines.append(f'<geom name="{b.name}_skin" class="skin" fromto="0 0 0 {length:.9g} 0 0" '
                             f'size="{skin.radius(b.name, radius):.9g}"/>')
            return lines
        centre, half = size
        lines = [f'<geom name="{b.name}" class="segment"{weigh} type="box" pos="{_fmt(centre)}" size="{_fmt(half)}"/>']
        if sized:
            palm = half if skin.palm_half is None else (half[0], *skin.palm_half)
            lines.append(f'<geom name="{b.name}_skin" class="skin" type="box" pos="{_fmt(centre)}" size="{_fmt(palm)}"/>')
        return lines

    def body(i, extra=()):
        b = bodies[i]
        quat = f' quat="{_fmt(b.quat)}"' if b.quat is not None else ""
        gravcomp = ' gravcomp="1"' if extra else ""
        return [
            f'<body name="{b.name}" pos="{_fmt(b.pos)}"{quat}{gravcomp}>',
            *extra,
            *[joint(n) for n in b.joints],
            *geom(b),
            *([f'<site name="{b.name.split("_")[0]}_tip" pos="{b.tip:.9g} 0 0"/>'] if b.tip is not None else []),
            *[line for c in children.get(i, ()) for line in body(c)],
            "</body>",
        ]

    if forearm == "fixed":
        world = body(0)
    elif forearm == "mocap":
        world = ['<body name="forearm_mocap" mocap="true">', *body(0), "</body>"]
    elif forearm == "free":
        world = [
            *body(0, extra=[
                # A free joint's six degrees of freedom as three slides along the world axes and a
                # ball (the same qpos and qvel layout), so translation and rotation each get the
                # drive servos' velocity feedback as joint damping of their own (see _drive_actuators).
                *(f'<joint name="forearm_drive_{a}" type="slide" axis="{v}" limited="false" '
                  f'damping="{2.0 * DRIVE_BANDWIDTH * DRIVE_MASS:.9g}"/>'
                  for a, v in (("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1"))),
                f'<joint name="forearm_drive_turn" type="ball" limited="false" '
                f'damping="{2.0 * DRIVE_BANDWIDTH * DRIVE_INERTIA:.9g}"/>',
                f'<inertial pos="0 0 0" mass="{DRIVE_MASS:.9g}" diaginertia="{_fmt([DRIVE_INERTIA] * 3)}"/>',
                '<site name="drive" pos="0 0 0"/>',
            ]),
            # Where the forearm should be, moved every step: the servos pull the drive to it.
            '<body name="drive_target" mocap="true"><site name="drive_target"/></body>',
        ]
    else:
        raise ValueError(f"forearm must be 'fixed', 'free' or 'mocap', not {forearm!r}")
    assets = []
    for i, collider in enumerate(colliders):
        mesh, geom_line = collider.mjcf(i)
        assets += mesh
        world.append(f'<body name="collider_{i}" mocap="true">{geom_line}</body>')
    tendons = springs.mjcf_tendons(DOF_NAMES) if springs is not None else []
    drive = _drive_actuators() if forearm == "free" else []
    if muscles is not None:
        drive += _muscle_actuators(muscles)
    return "\n".join(
        [
            f'<mujoco model="relaxed_hand_{g.side}">',
            '<compiler angle="radian" autolimits="true"/>',
            f'<option timestep="{TIMESTEP}" integrator="Euler" '
            f'gravity="0 0 {-paper_data.GRAVITY_M_S2}">',
            *([] if colliders else ['<flag contact="disable"/>']),
            "</option>",
            "<default>",
            f'<joint type="hinge" solreflimit="{_fmt(LIMIT_SOLREF)}" solimplimit="{_fmt(LIMIT_SOLIMP)}"/>',
            # Contacts as stiff as the limits; the hand's geoms collide with the colliders only.
            *([f'<geom solref="{_fmt(LIMIT_SOLREF)}" solimp="{_fmt(LIMIT_SOLIMP)}"/>'] if colliders else []),
            '<default class="segment">',
            f'<geom type="capsule" density="{g.density:.9g}" contype="{1 if colliders else 0}" conaffinity="0" '
            'rgba="0.85 0.7 0.6 1"/>',
            "</default>",
            *(['<default class="skin">', '<geom type="capsule" density="0" contype="1" conaffinity="0" group="3" '
               'rgba="0.85 0.7 0.6 0.3"/>', "</default>"] if sized else []),
            "</default>",
            *(["<asset>", *assets, "</asset>"] if assets else []),
            "<worldbody>",
            *world,
            "</worldbody>",
            *(["<tendon>", *tendons, "</tendon>"] if tendons else []),
            # The drive's servos first: a run's controls are ctrl[0:6].
            *(["<actuator>", *drive, "</actuator>"] if drive else []),
            "</mujoco>",
        ]
    )


def _drive_actuators():
    """The drive as six PD servos of the forearm's site on the target's (a Cartesian site
    transmission with a reference site): force = control - kp e - kv e', per axis of the target
    frame, e the forearm's offset (translation, rotation vector) from the target.  The control
    carries the feed-forward (mass x acceleration + kv x target velocity, in the target frame),
    so the whole drive runs inside MuJoCo's step.  The servos' damping on the forearm's own
    velocity, -kv x mass x velocity, is the same vector in any frame (one gain on every axis, a
    spherical body), so it is the drive joints' damping instead: Euler's integrator takes joint
    damping implicitly, and with no velocity-dependent actuator left it is implicitfast's step
    to rounding (measured: 1e-12 degree on the fast dance), without the actuator derivatives
    implicitfast computes for every actuator (9 % fewer instructions a step, callgrind, when the
    passive law was 150 actuators besides these six)."""
    kp, kv = DRIVE_BANDWIDTH**2, 2.0 * DRIVE_BANDWIDTH
    lines = []
    for i, name in enumerate(DRIVE_ACTUATORS):
        gear = [0.0] * 6
        gear[i] = 1.0
        scale = DRIVE_MASS if i < 3 else DRIVE_INERTIA
        lines.append(
            f'<general name="{name}" site="drive" refsite="drive_target" gear="{_fmt(gear)}" gainprm="1" '
            f'biastype="affine" biasprm="0 {-scale * kp:.9g} 0"/>'
        )
    return lines


def _muscle_actuators(stiffness):
    """The active muscles of every DOF (DOF_NAMES order) as two actuators: ``hold_<dof>``, force
    = control x (-K q), its control the DOF's tension; and ``feed_<dof>``, a motor whose control
    is the rest of the muscles' torque (tension x K x the set point, and the feed-forward; see
    :mod:`..physics.muscles`).  Their controls follow the drive's: ctrl[6:29] the tensions,
    ctrl[29:52] the motors'.  The muscles' damping is the joints' own, set for each stretch of
    frames at one tension (Euler's step takes joint damping implicitly: stable at any tension,
    where the same damping in the actuator, explicit, flung a little finger's last joint past its
    range)."""
    hold = [f'<general name="hold_{n}" joint="{n}" gaintype="affine" gainprm="0 {-float(k)!r} 0"/>'
            for n, k in zip(DOF_NAMES, stiffness)]
    return hold + [f'<motor name="feed_{n}" joint="{n}"/>' for n in DOF_NAMES]


def compile_model(xml):
    """Compile MJCF text; a compiler error becomes a GeometryError sentence."""
    try:
        return mujoco.MjModel.from_xml_string(xml)
    except ValueError as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else "unknown error"
        raise GeometryError(f"MuJoCo could not build the hand model: {msg}.") from None


def dof_qpos_addresses(model):
    """qpos index of every DOF (DOF_NAMES order) in a compiled hand model."""
    return np.array([model.jnt_qposadr[model.joint(n).id] for n in DOF_NAMES])


def dof_qvel_addresses(model):
    """qvel index of every DOF (DOF_NAMES order) in a compiled hand model."""
    return np.array([model.jnt_dofadr[model.joint(n).id] for n in DOF_NAMES])


def hand_mass(model):
    """Total mass of the hand bodies (kg), excluding any drive body."""
    return float(sum(model.body_mass[model.body(n).id] for n in BODY_JOINTS))

