"""Planning a window of frames, once, for every consumer: where the animation cuts and which
frames want their motion read at sub-frames.

A jump no arm can make (a cut, :func:`is_cut`) is not simulated as a swing: the simulation
restarts there from the relaxed pose.  Where the arm's motion changes fast from one frame to the
next (:func:`subframes_needed`), interpolating the forearm between whole frames leaves it off its
true path (a fast flick: over a degree, and a finger several degrees off a run read at 120 Hz),
so the consumer reads the scene at sub-frames inside that frame.  Where the motion is smooth
the interpolation's error is far below that; the thresholds and what they buy are in the
performance document.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Optional, Sequence, Union

import numpy as np

from ..rotations import rotation_log

# Where the forearm's motion changes faster than this from one frame to the next, its path
# inside the frame is read at sub-frames, at SUBFRAME_RATE_HZ.
SUBFRAME_TURN_DEG = 2.0
SUBFRAME_MOVE_M = 0.01
SUBFRAME_RATE_HZ = 120.0

# A cut (or a teleport): the forearm turns more than CUT_ANGLE_DEG, or the wrist moves more than
# CUT_DISTANCE_M, from one frame to the next, and CUT_RATIO times more than in the frame before
# and the frame after (a fast gesture builds up and slows down; a cut jumps between calm frames).
CUT_ANGLE_DEG = 35.0
CUT_DISTANCE_M = 0.3
CUT_RATIO = 3.0

Pose = tuple  # (position (3,), rotation (3, 3)), world, metres
Step = tuple  # (turn in degrees, wrist travel in metres) from one frame to the next


def is_cut(step: Step, around: Sequence[Step]) -> bool:
    """Whether the frame-to-frame ``step`` is a cut, given the steps ``around`` it (the one
    before and the one after, where there are)."""
    turn, move = step
    big_turn = turn > CUT_ANGLE_DEG and all(turn > CUT_RATIO * t for t, _ in around)
    big_move = move > CUT_DISTANCE_M and all(move > CUT_RATIO * m for _, m in around)
    return big_turn or big_move


def _turns(rotations: np.ndarray) -> np.ndarray:
    """(N-1, 3) rotation vectors (radians) from each of N forearm rotations to the next."""
    return rotation_log(rotations[1:] @ np.swapaxes(rotations[:-1], 1, 2))


def _steps(w: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.degrees(np.linalg.norm(w, axis=-1)), np.linalg.norm(np.diff(P, axis=0), axis=-1)


def _fast(w: np.ndarray, P: np.ndarray) -> np.ndarray:
    turn = np.degrees(np.linalg.norm(w[1:] - w[:-1], axis=-1))
    travel = np.linalg.norm(P[2:] - 2 * P[1:-1] + P[:-2], axis=-1)
    return (turn > SUBFRAME_TURN_DEG) | (travel > SUBFRAME_MOVE_M)


def frame_steps(positions: np.ndarray, rotations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(turn in degrees (N-1,), wrist travel in metres (N-1,)) from each of N consecutive poses
    (positions (N, 3), rotations (N, 3, 3)) to the next, in one pass."""
    P, R = np.asarray(positions, dtype=float), np.asarray(rotations, dtype=float)
    return _steps(_turns(R), P)


def frame_step(a: Pose, b: Pose) -> Step:
    """(turn in degrees, wrist travel in metres) from pose ``a`` to pose ``b``."""
    turn, move = frame_steps([a[0], b[0]], [a[1], b[1]])
    return float(turn[0]), float(move[0])


def subframes_per_frame(fps: float) -> int:
    """How many readings a frame gets where its motion changes fast (5 at 24 fps)."""
    return max(1, int(round(SUBFRAME_RATE_HZ / fps)))


def subframes_needed(positions: np.ndarray, rotations: np.ndarray) -> np.ndarray:
    """(N-2,) bools for N consecutive poses: whether the motion into pose k (k = 2..N-1) turns or
    travels otherwise than the motion into pose k-1 by more than the thresholds (the second
    difference: the arm accelerating or stopping hard within the frame), in one pass."""
    P, R = np.asarray(positions, dtype=float), np.asarray(rotations, dtype=float)
    if len(P) < 3:
        return np.zeros(0, dtype=bool)
    return _fast(_turns(R), P)


def needs_subframes(before: Optional[Pose], previous: Optional[Pose], current: Pose) -> bool:
    """:func:`subframes_needed` of the step from ``previous`` to ``current`` after the one from
    ``before``."""
    if before is None or previous is None:
        return False
    poses = (before, previous, current)
    return bool(subframes_needed([p for p, _ in poses], [R for _, R in poses])[0])


@dataclass(frozen=True)
class FramePlan:
    """How a window of consecutive frames is to be simulated.

    ``frames``: the window's whole frames, in order; ``run_start``: {frame: the frame its run
    started at}; ``cuts``: frames where the simulation restarts from rest; ``subframes``:
    {frame: sub-frame numbers inside the step that ends at it, to be read from the scene}.
    """

    frames: tuple
    run_start: dict
    cuts: frozenset = frozenset()
    subframes: dict = field(default_factory=dict)

    def wanted(self) -> list:
        """Every sub-frame to read, in order."""
        return [t for f in sorted(self.subframes) for t in self.subframes[f]]

    def between(self, readings: Sequence[Pose], time: Callable[[float], float]) -> dict:
        """{frame: [(time, position, rotation)]}: the readings of :meth:`wanted` (in its order)
        placed in the steps they belong to, each at ``time(sub-frame)`` seconds."""
        out, it = {}, iter(readings)
        for f in sorted(self.subframes):
            out[f] = [(time(t), *next(it)) for t in self.subframes[f]]
        return out


def plan_frames(frames: Sequence[int], positions: np.ndarray, rotations: np.ndarray, *, fps: float,
                run_start: Optional[int] = None, before: Sequence[Pose] = (),
                after: Union[None, Pose, Callable[[], Optional[Pose]]] = None,
                cuts: bool = True) -> FramePlan:
    """Plan the consecutive ``frames`` (N,) whose forearm poses are ``positions`` (N, 3) and
    ``rotations`` (N, 3, 3), at ``fps``.

    ``run_start``: the frame of the run that goes on into ``frames[0]`` (its state at the frame
    before is known); None: ``frames[0]`` starts a run (a bake's first frame).  ``before``: the
    poses of up to two frames just before ``frames[0]``, oldest first (what the steps into the
    first frames are measured from).  ``after``: the pose of the frame after the last, or a
    function that reads it (asked only where a cut at the last frame must see the step after
    it; None from it, or None here: no frame after).  ``cuts``: False plans no cuts.
    """
    frames = [int(f) for f in frames]
    first, last = frames[0], frames[-1]
    before = list(before)[-2:]
    P = [np.asarray(p, dtype=float) for p, _ in before] + list(np.asarray(positions, dtype=float))
    R = [np.asarray(r, dtype=float) for _, r in before] + list(np.asarray(rotations, dtype=float))
    span = list(range(first - len(before), last + 1))
    lazy_after = callable(after)
    if after is not None and not lazy_after:
        P.append(np.asarray(after[0], dtype=float))
        R.append(np.asarray(after[1], dtype=float))
        span.append(last + 1)
    pose = dict(zip(span, zip(P, R)))
    P, R = np.asarray(P), np.asarray(R)
    w = _turns(R) if len(P) > 1 else np.zeros((0, 3))  # once, for the cuts and the sub-frames both
    turns, moves = _steps(w, P)
    step_into = {g: (float(t), float(m)) for g, t, m in zip(span[1:], turns, moves)}
    fast = dict(zip(span[2:], _fast(w, P).tolist())) if len(P) > 2 else {}

    def step_after(f):
        if f + 1 not in pose and lazy_after and f == last:
            following = after()
            if following is not None:
                pose[f + 1] = following
                step_into[f + 1] = frame_step(pose[f], following)
        return step_into.get(f + 1)

    run = first if run_start is None else int(run_start)
    runs, cut_at, inside = {}, set(), {}
    n = subframes_per_frame(fps)
    for f in frames:
        step = step_into.get(f)
        if cuts and step is not None and (step[0] > CUT_ANGLE_DEG or step[1] > CUT_DISTANCE_M):
            around = [step_into[f - 1]] if f - 1 in step_into else []
            following = step_after(f)
            if following is not None:
                around.append(following)
            if is_cut(step, around):
                cut_at.add(f)
                run = f
        runs[f] = run
        if f not in cut_at and f - 2 >= run and fast.get(f, False) and n > 1:
            inside[f] = [f - 1 + j / n for j in range(1, n)]
    return FramePlan(tuple(frames), runs, frozenset(cut_at), inside)


__all__ = ["CUT_ANGLE_DEG", "CUT_DISTANCE_M", "CUT_RATIO", "FramePlan", "Pose", "SUBFRAME_MOVE_M",
           "SUBFRAME_RATE_HZ", "SUBFRAME_TURN_DEG", "frame_step", "frame_steps", "is_cut", "needs_subframes",
           "plan_frames", "subframes_needed", "subframes_per_frame"]
