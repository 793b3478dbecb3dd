"""Where a bake in contact spends its time (``make bench``): the kinematic rest and the dynamic
simulation of one hand held palm down over a table, in contact on every frame of 240, split into
MuJoCo's collision detection, the rest of its steps (the contact and limit solve, the
integration) and what runs around them in Python (the balance, the controls, the reach tests).

Collision detection is timed by running MuJoCo's collision pass alone over the run's own states;
a step's other work is the run's MuJoCo time less that."""

import os
import statistics
import sys
import time

import mujoco
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from relaxed_hand_addon import core  # noqa: E402
from relaxed_hand_addon.core import pipeline  # noqa: E402
from relaxed_hand_addon.core.contact import Collider, ColliderTrack  # noqa: E402
from relaxed_hand_addon.core.contact.rest import ContactRest  # noqa: E402
from relaxed_hand_addon.core.steps import run_to_end  # noqa: E402

FPS = 24.0
FRAMES = 240


def _track(hand):
    """The wrist swaying 2-4 cm over a table top, palm down: in contact on every frame."""
    t = np.arange(FRAMES) / FPS
    wrists = np.stack([0.02 * np.sin(t), np.zeros(FRAMES), 1.0 + 0.03 + 0.01 * np.sin(2.0 * t)], axis=1)
    table = Collider("table", "box", (0.5, 0.5, 0.02))
    tracks = (ColliderTrack(table, np.repeat([[0.2, 0.0, 0.98]], FRAMES, 0), np.repeat(np.eye(3)[None], FRAMES, 0)),)
    forearms = np.repeat(core.forearm_rotation(0.0, 0.0)[None], FRAMES, 0)
    return pipeline.Track(np.arange(FRAMES), t, wrists, forearms, colliders=tracks)


def _collision_seconds(model, states):
    """Seconds MuJoCo's collision pass takes over these qpos rows (one pass each)."""
    d = mujoco.MjData(model)
    t = time.perf_counter()
    for qpos, mocap in states:
        d.qpos[:] = qpos
        d.mocap_pos[:], d.mocap_quat[:] = mocap
        mujoco.mj_kinematics(model, d)
        mujoco.mj_collision(model, d)
    return time.perf_counter() - t


def kinematic_breakdown(hand, km, track, repeats=3):
    rest = ContactRest(hand, [track.colliders[0].collider])
    inner, recorded = [], []
    run = rest._run

    def timed_run(controls, step=None):
        t = time.perf_counter()
        out = run(controls, step)
        inner.append(time.perf_counter() - t)
        m = rest.sim.model
        nu, nm = m.nu, rest.nmocap
        for k in range(0, len(controls), 4):
            recorded.append((out[0][k].copy(), (controls[k, nu:nu + 3 * nm].reshape(nm, 3),
                                                controls[k, nu + 3 * nm:].reshape(nm, 4))))
        return out

    rest._run = timed_run
    totals = []
    for _ in range(repeats):
        inner.clear()
        recorded.clear()
        t = time.perf_counter()
        q = pipeline.kinematic_track_angles(km, track, rest)
        totals.append((time.perf_counter() - t, sum(inner)))
    total, mj = min(totals)
    collision = _collision_seconds(rest.sim.model, recorded) * 4  # every 4th step sampled
    free = pipeline.Track(track.frames, track.times, track.positions, track.rotations)
    lookup = statistics.median([_seconds(lambda: pipeline.kinematic_track_angles(km, free)) for _ in range(repeats)])
    assert np.all(np.isfinite(q))
    return _shares(total, mj, collision, {"lookup_only_ms_per_frame": lookup / FRAMES * 1e3})


def dynamic_breakdown(hand, km, track, repeats=3):
    from relaxed_hand_addon.core.physics import dynamics

    inner = []
    original = dynamics.ForearmDrive.run_states

    def timed(self, controls, timestep=None):
        t = time.perf_counter()
        out = original(self, controls, timestep)
        inner.append((time.perf_counter() - t, self, controls, out[0]))
        return out

    dynamics.ForearmDrive.run_states = timed
    try:
        totals = []
        for _ in range(repeats):
            inner.clear()
            t = time.perf_counter()
            run_to_end(pipeline.simulate_track_steps(hand, track, fps=FPS, guess=km.lookup))
            totals.append((time.perf_counter() - t, list(inner)))
    finally:
        dynamics.ForearmDrive.run_states = original
    total, runs = min(totals, key=lambda r: r[0])
    mj = sum(r[0] for r in runs)
    collision = 0.0
    for _, drive, controls, qpos in runs:
        nu, nm = drive.nu, drive.nmocap
        rows = [(qpos[k], (controls[k, nu:nu + 3 * nm].reshape(nm, 3), controls[k, nu + 3 * nm:].reshape(nm, 4)))
                for k in range(0, len(controls), 4)]
        collision += _collision_seconds(drive.sim.model, rows) * 4
    return _shares(total, mj, collision, {})


def _seconds(fn):
    t = time.perf_counter()
    fn()
    return time.perf_counter() - t


def _shares(total, mujoco_seconds, collision, extra):
    return {"ms_per_frame": total / FRAMES * 1e3,
            "collision_detection_share": collision / total,
            "mujoco_step_rest_share": (mujoco_seconds - collision) / total,
            "python_share": (total - mujoco_seconds) / total, **extra}


def contact_benchmarks():
    """The kinematic and the dynamic solve of the 240 frames in contact (core only: the bakes'
    own figures, with the scene reading and key writing, are in side_by_side.py)."""
    hand = core.tune(core.default_hand("right"))
    km = core.sample(hand)
    track = _track(hand)
    return {"kinematic_rest": kinematic_breakdown(hand, km, track), "dynamic": dynamic_breakdown(hand, km, track)}


if __name__ == "__main__":
    import json

    print(json.dumps(contact_benchmarks(), indent=2))
