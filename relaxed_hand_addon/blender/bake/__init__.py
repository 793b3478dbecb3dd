"""Baking: the relaxed hands written as keys into a copy of the animator's action."""
