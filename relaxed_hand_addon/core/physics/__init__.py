"""Statics and dynamics of the hand: the kinematic tree and its gravity torques (tree),
free static equilibria (statics), the simulation with the forearm following a
trajectory (dynamics), and the spline that samples that trajectory (spline)."""
