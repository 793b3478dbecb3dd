"""The Blender side: everything that imports bpy, grouped by feature.

- :mod:`.common`: what the features share: reading rigs and scenes, writing poses, model
  storage in the .blend, the built hands, operator helpers, handler pausing;
- :mod:`.build`, :mod:`.bake`, :mod:`.live`: the three features, each with its operators;
- :mod:`.properties` and :mod:`.panel`: the per-hand settings stored in the .blend and the
  N-panel over all three; :mod:`.session`: the one registry of what a session holds.

It converts Blender data into the plain tables and tracks the layers below take and their
results back into pose bones and keys; it holds no physics.  Registration is here, from one
list of classes and one of handlers.
"""

import atexit

import bpy

# The handle of ``blender -c relaxed_hand`` while registered: registration's own state.
_CLI = []


def _registered():
    """(classes in registration order, (handler list name, function) pairs).  Imported here,
    not at the package's import: on Blender 4.5 a package that holds its registered submodules
    from import time makes the Python interpreter hang (or crash) at exit when the add-on is
    still registered then (measured with the pip bpy 4.5.15; 5.3 does not)."""
    from . import panel, properties
    from .bake import operators as bake_ops
    from .build import operators as build_ops
    from .contact import operators as contact_ops
    from .live import handlers as live
    from .live import operators as live_ops

    classes = (*properties.CLASSES, *build_ops.CLASSES, *live_ops.CLASSES, *bake_ops.CLASSES, *contact_ops.CLASSES,
               *panel.CLASSES)
    return classes, live.handlers()


def register(cli_command=None):
    """Register the add-on's classes and handlers; ``cli_command`` (the command line's entry,
    passed in by the package so that this layer never imports the command line) becomes
    ``blender -c relaxed_hand`` where Blender offers command-line commands (4.2+)."""
    from . import properties
    from .common.handlers import remove_ours
    from .session import SESSION

    classes, handlers = _registered()
    for cls in classes:
        bpy.utils.register_class(cls)
    bpy.types.Object.relaxed_hand = bpy.props.PointerProperty(type=properties.RelaxedHandSettings)
    remove_ours({name for name, _ in handlers})
    for name, fn in handlers:
        getattr(bpy.app.handlers, name).append(fn)
    atexit.unregister(SESSION.join_runs)  # once, however often registered
    atexit.register(SESSION.join_runs)
    if cli_command is not None and hasattr(bpy.utils, "register_cli_command") and not _CLI:
        _CLI.append(bpy.utils.register_cli_command("relaxed_hand", cli_command))


def unregister():
    from .common.handlers import remove_ours
    from .session import SESSION

    while _CLI:
        bpy.utils.unregister_cli_command(_CLI.pop())
    classes, handlers = _registered()
    remove_ours({name for name, _ in handlers})
    atexit.unregister(SESSION.join_runs)
    SESSION.clear()
    del bpy.types.Object.relaxed_hand
    for cls in reversed(classes):
        bpy.utils.unregister_class(cls)
