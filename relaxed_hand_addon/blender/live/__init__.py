"""Live mode: the frame handlers that pose the hands as the scene plays, their simulation caches
and the poses prepared ahead of each frame."""
