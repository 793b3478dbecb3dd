"""The Blender side: everything that imports bpy.

It converts Blender data into the plain tables the layers below take (bone
tables for :mod:`..rig`, arrays for :mod:`..core`) and their results back
into pose bones and keys; it holds no physics.  Registration is here:
properties, operators, the panel, the live handler and, when the caller hands
it one, the ``blender -c relaxed_hand`` command.
"""

import bpy

_CLI = []  # the handle of ``blender -c relaxed_hand``, held for unregister


def _modules():
    """The modules that register something, in registration order.  Imported here, not at
    the package's import: on Blender 4.5 a package that holds its registered submodules
    from import time makes the Python interpreter hang (or crash) at exit when the add-on
    is still registered then (measured with the pip bpy 4.5.15; 5.3 does not)."""
    from . import live, operators, panel, properties

    return (properties, operators, panel, live)


def register(cli_command=None):
    """Register the add-on's classes and handlers; ``cli_command`` (the command line's entry,
    passed in by the package so that this layer never imports the command line) becomes
    ``blender -c relaxed_hand`` where Blender offers command-line commands (4.2+)."""
    for m in _modules():
        m.register()
    if cli_command is not None and hasattr(bpy.utils, "register_cli_command") and not _CLI:
        _CLI.append(bpy.utils.register_cli_command("relaxed_hand", cli_command))


def unregister():
    while _CLI:
        bpy.utils.unregister_cli_command(_CLI.pop())
    for m in reversed(_modules()):
        m.unregister()
