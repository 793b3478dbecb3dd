"""A tuned hand: its geometry, its passive joints (the paper's or the physiological law), damping."""

from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import TuningError
from ..hand import mjcf
from ..hand.dofs import DOF_INDEX, DOF_NAMES, N_DOF, damping_group
from ..hand.geometry import HandGeometry
from ..physics import passive
from ..physics.passive import DEFAULT_LAW
from ..physics.tree import Tree

PASSIVE_MODELS = ("physiological", "paper")
DEFAULT_LIMIT_STIFFNESS_RATIO = 100.0  # paper: k_lim "many times higher" than ks
# The DOF the tenodesis springs also pull: the wrist's flexion.
TENODESIS_PARTNER = DOF_INDEX["wrist_flexion"]


@dataclass(frozen=True)
class TunedHand:
    """A tuned hand: geometry and the passive parameters of every DOF (radians, SI).

    ``passive``: "paper" (linear springs, ``stiffness`` about ``set_points``,
    [NS06] eq. 1) or "physiological" (:mod:`..physics.passive`: mid-range
    stiffness ``stiffness`` about the rest angle ``set_points``, stiffening
    ``end_ratios``-fold toward the range ends, finger rest angles shifted by
    the wrist's flexion with slopes ``coupling`` when ``tenodesis``), realised as
    ``spring_law`` says (:data:`..physics.passive.LAWS`: "cubic" since the law's springs
    became tendon springs, "staircase" for hands stored before).
    Damping is ``damping`` on every joint.  ``report`` is a JSON-serialisable
    record of the tuning (residuals, times, the law per joint).
    """

    geometry: HandGeometry
    set_points: tuple
    stiffness: tuple
    damping: tuple
    damping_factors: dict
    ranges: tuple
    limit_mode: str = "mujoco"
    limit_stiffness_ratio: float = DEFAULT_LIMIT_STIFFNESS_RATIO
    deviations: tuple = ()
    report: dict = field(default_factory=dict)
    passive: str = "paper"
    tenodesis: bool = False
    end_ratios: tuple = ()
    coupling: tuple = ()
    spring_law: str = DEFAULT_LAW

    @property
    def side(self):
        return self.geometry.side

    @property
    def limit_stiffness(self):
        """Per-DOF k_lim of the paper's penalty limits (eq. 2)."""
        return np.asarray(self.stiffness) * self.limit_stiffness_ratio

    @property
    def springs(self):
        """The physiological law's :class:`~..physics.passive.PassiveSprings` (cached), or None
        for the paper's linear joint springs."""
        if self.passive != "physiological":
            return None
        s = self.__dict__.get("_springs")
        if s is None:
            s = passive.build_springs(self.set_points, self.stiffness, self.ranges, self.end_ratios,
                                      self.coupling, np.full(N_DOF, TENODESIS_PARTNER), law=self.spring_law)
            object.__setattr__(self, "_springs", s)
        return s

    def with_damping_factors(self, factors, report=None):
        """This hand with damping kd = factor x stiffness per damping group (and ``report`` if
        given); its statics tree and springs carry over, since damping changes neither."""
        ks = np.asarray(self.stiffness)
        kd = np.array([factors[damping_group(n)] * ks[i] for i, n in enumerate(DOF_NAMES)])
        out = replace(self, damping=tuple(kd), damping_factors=dict(factors),
                      report=self.report if report is None else report)
        object.__setattr__(out, "_tree", self.tree)
        if self.springs is not None:
            object.__setattr__(out, "_springs", self.springs)
        return out

    def statics_args(self):
        """The passive-law arguments of :func:`..physics.statics.equilibrium` after gravity:
        (set_points, stiffness, ranges, limit_mode, limit_stiffness) and ``springs=``."""
        return (self.set_points, self.stiffness, self.ranges, self.limit_mode, self.limit_stiffness), \
            {"springs": self.springs}

    def mjcf(self, forearm="fixed", muscles=False, colliders=(), skin=None):
        """MJCF text of this hand (``forearm`` 'fixed', 'free' or 'mocap'; ``muscles``: with the
        active muscles of :mod:`..physics.muscles`, ``colliders``: with these
        :class:`..contact.Collider` s as mocap bodies, both for a free or mocap forearm; ``skin``:
        the hand's collision shapes from its skin, :class:`..contact.shapes.ContactShapes`)."""
        held = None
        if muscles:
            from ..physics.muscles import hold_muscles

            held = hold_muscles(self).stiffness
        return mjcf.build_mjcf(
            self.geometry, self.set_points, self.stiffness, self.damping, self.limit_mode, forearm, self.ranges,
            springs=self.springs, muscles=held, colliders=colliders, skin=skin,
        )

    def compiled(self, forearm="fixed", muscles=False):
        """This hand's compiled MuJoCo model (``forearm`` 'fixed' or 'free'), compiled once per
        hand and kind (cached on the instance; a derived hand, with other damping say, compiles
        its own).  Shared: callers that change it copy it first (``copy.copy``, a fraction of a
        compile), as :class:`..physics.dynamics.HandSim` does."""
        models = self.__dict__.get("_compiled")
        if models is None:
            models = {}
            object.__setattr__(self, "_compiled", models)
        model = models.get((forearm, muscles))
        if model is None:
            model = models[(forearm, muscles)] = mjcf.compile_model(self.mjcf(forearm=forearm, muscles=muscles))
        return model

    @property
    def tree(self):
        """Batched statics tree (cached on the instance)."""
        t = self.__dict__.get("_tree")
        if t is None:
            t = Tree.from_layout(self.geometry)
            object.__setattr__(self, "_tree", t)
        return t

    def to_dict(self):
        """Plain JSON-serialisable dict (the model file stores this)."""
        out = {
            "geometry": self.geometry.to_dict(),
            "set_points": list(map(float, self.set_points)),
            "stiffness": list(map(float, self.stiffness)),
            "damping": list(map(float, self.damping)),
            "damping_factors": {k: float(v) for k, v in self.damping_factors.items()},
            "ranges": [list(map(float, r)) for r in self.ranges],
            "limit_mode": self.limit_mode,
            "limit_stiffness_ratio": float(self.limit_stiffness_ratio),
            "deviations": [None if d is None else float(d) for d in self.deviations],
            "report": self.report,
            "passive": self.passive,
        }
        if self.passive == "physiological":
            out["tenodesis"] = bool(self.tenodesis)
            out["end_ratios"] = [list(map(float, r)) for r in self.end_ratios]
            out["coupling"] = list(map(float, self.coupling))
            out["spring_law"] = self.spring_law
        return out

    @staticmethod
    def from_dict(d):
        """Inverse of :meth:`to_dict`, with checks.  A record from before the physiological
        model (no "passive" key) is the paper's; a physiological one from before the cubic
        springs (no "spring_law" key) keeps the staircase it was sampled with."""
        try:
            passive_model = str(d.get("passive", "paper"))
            physiological = passive_model == "physiological"
            hand = TunedHand(
                geometry=HandGeometry.from_dict(d["geometry"]),
                set_points=tuple(float(x) for x in d["set_points"]),
                stiffness=tuple(float(x) for x in d["stiffness"]),
                damping=tuple(float(x) for x in d["damping"]),
                damping_factors={str(k): float(v) for k, v in d["damping_factors"].items()},
                ranges=tuple((float(a), float(b)) for a, b in d["ranges"]),
                limit_mode=str(d["limit_mode"]),
                limit_stiffness_ratio=float(d["limit_stiffness_ratio"]),
                deviations=tuple(None if x is None else float(x) for x in d.get("deviations", [])),
                report=dict(d.get("report", {})),
                passive=passive_model,
                tenodesis=bool(d.get("tenodesis", False)) if physiological else False,
                end_ratios=tuple((float(a), float(b)) for a, b in d["end_ratios"]) if physiological else (),
                coupling=tuple(float(x) for x in d["coupling"]) if physiological else (),
                spring_law=str(d.get("spring_law", "staircase")) if physiological else DEFAULT_LAW,
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise TuningError(f"The tuned hand record is incomplete or malformed ({exc}).") from None
        names = ("set_points", "stiffness", "damping", "ranges") + (("end_ratios", "coupling") if physiological else ())
        for name in names:
            arr = np.asarray(getattr(hand, name), dtype=float)
            if arr.shape[0] != N_DOF or not np.all(np.isfinite(arr)):
                raise TuningError(f"The tuned hand's {name.replace('_', ' ')} are not {N_DOF} finite values.")
        if np.any(np.asarray(hand.stiffness) <= 0) or np.any(np.asarray(hand.damping) < 0):
            raise TuningError("The tuned hand has a non-positive stiffness or a negative damping.")
        if hand.limit_mode not in mjcf.LIMIT_MODES:
            raise TuningError(f"The tuned hand's limit mode {hand.limit_mode!r} is unknown.")
        if hand.passive not in PASSIVE_MODELS:
            raise TuningError(f"The tuned hand's passive model {hand.passive!r} is unknown.")
        if hand.spring_law not in passive.LAWS:
            raise TuningError(f"The tuned hand's spring law {hand.spring_law!r} is unknown.")
        if physiological and np.any(np.asarray(hand.end_ratios) < 1.0):
            raise TuningError("The tuned hand's end stiffening ratios must be at least 1.")
        return hand
