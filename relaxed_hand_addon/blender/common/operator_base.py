"""What the add-on's operators share: the active armature, error sentences, modal progress."""

from bpy.props import IntProperty

from ...core.errors import RelaxedHandError


def armature(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == "ARMATURE" else None


def sentence(exc, doing):
    """What the user reads for an error: our own sentence, or one naming an unexpected failure
    (never a traceback)."""
    if isinstance(exc, RelaxedHandError):
        return str(exc)
    return f"The {doing} failed: {exc or type(exc).__name__}."


def polled_armature(cls, context, must_edit=False):
    """The active armature for an operator's ``poll``, or None with the reason shown in the UI."""
    obj = armature(context)
    if obj is None:
        cls.poll_message_set("Select an armature")
        return None
    if must_edit and not editable(obj):
        cls.poll_message_set("The armature is linked: make a library override first")
        return None
    return obj


def editable(obj):
    return obj is not None and (obj.library is None or obj.override_library is not None)


class ModalProgress:
    """Status-bar progress and an Esc hint around a timer-driven modal operator."""

    def _begin(self, context, doing, interval):
        wm = context.window_manager
        wm.progress_begin(0, 100)
        self._timer = wm.event_timer_add(interval, window=context.window)
        wm.modal_handler_add(self)
        context.workspace.status_text_set(f"Relaxed Hand: {doing}... (Esc to cancel)")
        return {"RUNNING_MODAL"}

    def _finish(self, context):
        wm = context.window_manager
        wm.event_timer_remove(self._timer)
        wm.progress_end()
        context.workspace.status_text_set(None)


class ArmatureEditOperator:
    """An operator that edits the active, editable armature's settings (undoable)."""

    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return polled_armature(cls, context, must_edit=True)


class OneHandOperator:
    """An operator on one hand (``hand_index``) of the active, editable armature."""

    bl_options = {"REGISTER", "UNDO"}

    hand_index: IntProperty(default=0)

    @classmethod
    def poll(cls, context):
        obj = armature(context)
        return obj is not None and editable(obj) and len(obj.relaxed_hand.hands) > 0

    def execute(self, context):
        hands = armature(context).relaxed_hand.hands
        if not 0 <= self.hand_index < len(hands):
            self.report({"ERROR"}, f"There is no hand number {self.hand_index}.")
            return {"CANCELLED"}
        self.apply(hands[self.hand_index])
        return {"FINISHED"}



__all__ = ["ArmatureEditOperator", "ModalProgress", "OneHandOperator", "armature", "editable", "polled_armature", "sentence"]
