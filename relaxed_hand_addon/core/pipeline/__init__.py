"""The frame pipeline: a track of forearm poses in, each frame's 23 DOF angles out.

Both consumers in Blender, the bake and the live mode, hand it a :class:`Track` (whole frames,
their times and the forearm's world poses) and take angles back; neither plans frames itself.

- :func:`plan_frames` decides, once and by one rule, where the animation cuts (the simulation
  restarts from the relaxed pose there) and which frames want their motion read at sub-frames;
- :func:`kinematic_angles` gives the lookup's angles, :func:`kinematic_track_angles` a whole
  track's, rested on its colliders (:mod:`..contact.rest`);
- :func:`simulate_plan` / :func:`simulate_plan_steps` run the dynamic hand through a planned
  window from a given state (or from rest), restarting at the plan's cuts.
"""

from .planning import FramePlan, Pose, plan_frames
from .solving import kinematic_angles, kinematic_track_angles, simulate_plan, simulate_plan_steps, simulate_track_steps
from .track import Track, whole_frames

__all__ = ["FramePlan", "Pose", "Track", "kinematic_angles", "kinematic_track_angles", "plan_frames", "simulate_plan",
           "simulate_plan_steps", "simulate_track_steps", "whole_frames"]
