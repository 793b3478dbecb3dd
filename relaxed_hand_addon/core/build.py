"""Building a hand's kinematic model in one call: tune, then sample, with the damping fit
overlapped.

The grid is statics only, so it needs the tuned stiffness but not the damping;
the damping fit is MuJoCo simulation, which releases the GIL.  So the fit runs
in a worker thread while this thread samples the grid: on two cores the build
takes about the longer of the two instead of their sum.  The result is the
same as ``sample(tune(...))`` (the same calls, in another order; a test
checks it).
"""

from __future__ import annotations

import threading
import time
from typing import Callable, Optional

from .blas_threads import one_blas_thread
from .hand.geometry import HandGeometry
from .lookup.kinematic_model import KinematicModel
from .lookup.sampling import sample
from .tuning import scaled_stiffness, tune, with_damping
from .tuning.damping import fit_damping_factors


@one_blas_thread
def build(hand: HandGeometry, set_points=None, deviations=None, *, passive: str = "physiological",
          tenodesis: bool = True, stiffness_scale: Optional[dict] = None, rotation_step_deg: float = 2.0,
          progress: Optional[Callable[[float], None]] = None, relaxation_times: Optional[dict] = None) -> KinematicModel:
    """A :class:`KinematicModel` of ``hand`` (a HandGeometry): ``tune`` with these settings,
    stiffness (and damping) scaled by ``stiffness_scale`` ({"wrist", "thumb", "fingers"}, as
    :func:`scaled_stiffness`), sampled on the static grid.  ``progress(fraction)`` is called
    as the grid fills (an exception it raises, such as a cancel, stops the build)."""
    started = time.perf_counter()
    statics_hand, pending = tune(hand, set_points=set_points, deviations=deviations, passive=passive,
                                 tenodesis=tenodesis, relaxation_times=relaxation_times, fit_damping=None)
    fitted = {}
    stop = threading.Event()

    def fit():
        try:
            fitted["result"] = fit_damping_factors(statics_hand, pending["times"], stop=stop)
        except BaseException as exc:  # re-raised in the caller's thread
            fitted["error"] = exc

    worker = threading.Thread(target=fit, name="relaxed_hand damping fit", daemon=True)
    worker.start()
    try:
        scale = {k: v for k, v in (stiffness_scale or {}).items() if v != 1.0}
        grid_hand = scaled_stiffness(statics_hand, **scale) if scale else statics_hand
        km = sample(grid_hand, rotation_step_deg=rotation_step_deg, progress=progress)
    except BaseException:
        # A cancel (from ``progress``) or an error: the fit stops at its next release and
        # is waited for, so no simulation outlives the build (one left running crashed
        # Blender 4.5 later in the session).
        stop.set()
        worker.join()
        raise
    worker.join()
    if "error" in fitted:
        raise fitted["error"]
    tuned = with_damping(statics_hand, pending, *fitted["result"])
    if scale:
        tuned = scaled_stiffness(tuned, **scale)
    return km.with_hand(tuned, build_seconds=time.perf_counter() - started)
