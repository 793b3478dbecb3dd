"""Relaxed Hand: wrist and fingers that hang and swing naturally under gravity.

Neff & Seidel 2006, "Modeling Relaxed Hand Shape for Character Animation", as
a Blender extension.  The physics lives in :mod:`relaxed_hand_addon.core`
(numpy + MuJoCo, no Blender); this package's other modules are the Blender
side.  Importing the package does not import bpy, so the core can be used
from any Python.
"""


def register():
    from . import blender_registration

    blender_registration.register()


def unregister():
    from . import blender_registration

    blender_registration.unregister()
