"""Contact: the objects an armature's hands rest on (its colliders), and their operators."""
