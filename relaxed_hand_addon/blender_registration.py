"""Registering the Blender side: properties, operators, the panel, the live handler."""

from . import live, operators, panel, properties

MODULES = (properties, operators, panel, live)


def register():
    for m in MODULES:
        m.register()


def unregister():
    for m in reversed(MODULES):
        m.unregister()
