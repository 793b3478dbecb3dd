"""Relaxed Hand core: Neff & Seidel 2006 on numpy and MuJoCo, with no Blender import.

Public API (angles in radians, SI units)::

    hand = default_hand(side="right")           # HandGeometry
    model = tune(hand)                          # TunedHand: physiological passive joints (default)
    paper = tune(hand, passive="paper")         # the paper's linear springs
    q = steady_state(model, inclination, rotation)      # (23,) DOF_NAMES order
    Q = simulate(model, times, forearm_positions, forearm_quaternions)  # (T, 23)
    inclination, rotation = orientation(R)      # forearm world rotation -> angles
    km = sample(model, method="static", rotation_step_deg=2)
    km = build(hand, rotation_step_deg=2)       # tune + sample in one call (the damping fit overlapped)
    km.lookup(inclination, rotation); km.lookup_many(incs, rots)
    km.save(path); km = load_model(path)
"""

import numpy as np

from .blas_threads import one_blas_thread
from .hand.dofs import DOF_NAMES, FINGERS, GROUPS, N_DOF, joint_range, joint_ranges
from .pipeline.solving import simulate
from .errors import GeometryError, ModelFileError, RelaxedHandError, SimulationError, TrajectoryError, TuningError
from .hand.geometry import FingerGeometry, HandGeometry, ThumbGeometry, default_hand, mirrored
from .lookup.kinematic_model import FORMAT_VERSION, KinematicModel, load_model, model_from_bytes
from .forearm import forearm_rotation, gravity_vector, orientation
from .lookup.sampling import sample
from .physics.relaxed import equilibrium_poses
from .physics.statics import equilibrium
from .tuning import PASSIVE_MODELS, TunedHand, scaled_stiffness, tune
from .build import build


def steady_state(model: TunedHand, inclination: float, rotation: float) -> np.ndarray:
    """Relaxed pose of a tuned hand: 23 angles (radians, DOF_NAMES order).

    The free static equilibrium under gravity.  The physiological model has one
    (physics/relaxed.py).  Where the paper's tuned hand is bistable (raised
    forearm, palm up), the one reached along the paper's sweep: from hanging,
    raising the forearm at this rotation (:func:`swept_poses`).

    ``inclination``/``rotation`` in radians (docs/conventions.md; rotation 0 = palm
    down at a horizontal forearm, positive right-handed about the distal axis).
    """
    return steady_states(model, [inclination], [rotation])[0]


def swept_poses(*args, **kwargs):
    """The paper's bistable hand's relaxed poses, each the branch reached along the paper's sweep
    (:func:`.folds.branches.swept_poses`: the fold machinery, imported only when asked)."""
    from .folds.branches import swept_poses as follow_branches

    return follow_branches(*args, **kwargs)


@one_blas_thread
def steady_states(model: TunedHand, inclinations, rotations) -> np.ndarray:
    """Vectorised :func:`steady_state`: (N,) and (N,) radians -> (N, 23)."""
    if model.passive == "physiological":
        q, ok = equilibrium_poses(model, inclinations, rotations)
    else:
        q, ok = swept_poses(
            model.tree,
            inclinations,
            rotations,
            model.set_points,
            model.stiffness,
            model.ranges,
            model.limit_mode,
            model.limit_stiffness,
        )
    if not ok.all() or not np.all(np.isfinite(q)):
        raise SimulationError("The static equilibrium did not converge for this orientation.")
    return q


__all__ = [
    "DOF_NAMES",
    "FINGERS",
    "GROUPS",
    "N_DOF",
    "PASSIVE_MODELS",
    "FORMAT_VERSION",
    "FingerGeometry",
    "GeometryError",
    "HandGeometry",
    "KinematicModel",
    "ModelFileError",
    "RelaxedHandError",
    "SimulationError",
    "ThumbGeometry",
    "TrajectoryError",
    "TunedHand",
    "TuningError",
    "build",
    "default_hand",
    "equilibrium",
    "swept_poses",
    "forearm_rotation",
    "gravity_vector",
    "joint_range",
    "joint_ranges",
    "load_model",
    "mirrored",
    "model_from_bytes",
    "orientation",
    "sample",
    "scaled_stiffness",
    "simulate",
    "steady_state",
    "steady_states",
    "tune",
]
