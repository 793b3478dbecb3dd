"""Relaxed Hand: wrist and fingers that hang and swing naturally under gravity.

Neff & Seidel 2006, "Modeling Relaxed Hand Shape for Character Animation", as
a Blender extension, in three layers with imports in one direction:

- :mod:`.core`: the physics (numpy + MuJoCo, no Blender);
- :mod:`.rig`: reading rigs from plain bone tables (numpy, no Blender);
- :mod:`.blender`: everything that imports bpy;

and the command line (:mod:`.cli`) on top.  Importing the package does not
import bpy, so the core and the rig reading can be used from any Python.
"""

from .version import __version__  # noqa: F401


def register():
    from . import blender
    from .cli import blender_command

    blender.register(cli_command=blender_command)


def unregister():
    from . import blender

    blender.unregister()
