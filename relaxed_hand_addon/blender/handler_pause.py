"""Pausing the add-on's frame handlers while a bake evaluates frames itself.

A bake steps through frames with ``frame_set``; the live mode's handler would
pose the hands at each of them.  The add-on's handlers are recognised by
their module, so this needs no import of the live mode.
"""

import contextlib

import bpy

_TOP = __name__.split(".blender.")[0]  # "relaxed_hand_addon", or the extension's package


def _ours(handler):
    return getattr(handler, "__module__", "").startswith(_TOP + ".")


@contextlib.contextmanager
def frame_handlers_paused():
    """Inside the block the add-on's ``frame_change_post`` handlers are out; they are
    put back afterwards, in their place, also after an error."""
    handlers = bpy.app.handlers.frame_change_post
    taken = [(i, h) for i, h in enumerate(handlers) if _ours(h)]
    for _, h in reversed(taken):
        handlers.remove(h)
    try:
        yield
    finally:
        for i, h in taken:
            if not any(x is h for x in handlers):
                handlers.insert(min(i, len(handlers)), h)
