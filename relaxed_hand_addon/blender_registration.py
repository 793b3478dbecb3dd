"""Registering the Blender side: properties, operators, the panel, the live handler, the CLI."""

import bpy

from . import live, operators, panel, properties

MODULES = (properties, operators, panel, live)
_CLI = []  # the handle of ``blender -c relaxed_hand``, held for unregister


def register():
    for m in MODULES:
        m.register()
    if hasattr(bpy.utils, "register_cli_command") and not _CLI:
        from .cli import blender_command

        _CLI.append(bpy.utils.register_cli_command("relaxed_hand", blender_command))


def unregister():
    while _CLI:
        bpy.utils.unregister_cli_command(_CLI.pop())
    for m in reversed(MODULES):
        m.unregister()
