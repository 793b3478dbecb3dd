"""Reading rigs, without Blender: plain bone tables in, a hand for the core out.

``bones`` (name -> :class:`.bones.Bone`: parent, rest head and tail) ->
:func:`.mapping.detect_hands` (the naming conventions of rig families are the
tables of :mod:`.conventions`; then the tree's shape) -> :func:`.measure.measure`
(frames, segment lengths in metres, the rig's own rest angles) -> the core's
``HandGeometry``.  Imports numpy and :mod:`..core` only.
"""
