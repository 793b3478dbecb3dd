"""The add-on's handlers: which are ours, and the one way to pause them.

A bake, and the live mode reading frames itself, step through frames with ``frame_set``; the
live mode's handlers would pose the hands at each of them.  The add-on's handlers are
recognised by their module, so this needs no import of the live mode.
"""

import contextlib

import bpy

_TOP = __name__.split(".blender.")[0]  # "relaxed_hand_addon", or the extension's package


def ours(handler):
    """Whether a handler function is one of the add-on's."""
    return getattr(handler, "__module__", "").startswith(_TOP + ".")


def remove_ours(lists):
    """Take every handler of the add-on's out of Blender's handler ``lists`` (their names; a
    reloaded module brings new function objects: they are recognised by module, not by
    identity)."""
    for name in lists:
        handlers = getattr(bpy.app.handlers, name)
        for h in [h for h in handlers if ours(h)]:
            handlers.remove(h)


@contextlib.contextmanager
def frame_handlers_paused():
    """Inside the block the add-on's ``frame_change_pre``, ``frame_change_post`` and
    ``depsgraph_update_post`` handlers are out (the bake's own frame changes are no edits for
    the live caches); they are put back afterwards, in their place, also after an error.  Safe
    inside one of those handlers: Blender walks its list by index, and the list is whole again
    when the handler returns."""
    h = bpy.app.handlers
    lists = (h.frame_change_pre, h.frame_change_post, h.depsgraph_update_post)
    taken = [[(i, h) for i, h in enumerate(handlers) if ours(h)] for handlers in lists]
    for handlers, mine in zip(lists, taken):
        for _, h in reversed(mine):
            handlers.remove(h)
    try:
        yield
    finally:
        for handlers, mine in zip(lists, taken):
            for i, h in mine:
                if not any(x is h for x in handlers):
                    handlers.insert(min(i, len(handlers)), h)
