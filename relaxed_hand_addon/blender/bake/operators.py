"""Baking: bake the relaxed hands to keys, restore the animator's action."""

import bpy
from bpy.props import IntProperty

from . import baking
from ..common.operator_base import ModalProgress, armature, editable, sentence
from ...core.errors import RelaxedHandError


class RELAXEDHAND_OT_bake(ModalProgress, bpy.types.Operator):
    """Bake the relaxed hands to keyframes in a copy of the active action (the original is kept)"""

    bl_idname = "relaxed_hand.bake"
    bl_label = "Bake Relaxed Hands"
    bl_options = {"REGISTER", "UNDO"}

    mode: bpy.props.EnumProperty(
        name="Mode",
        items=[("kinematic", "Kinematic", "The lookup: instant, no inertia"),
               ("dynamic", "Dynamic", "Simulate the tuned hand following the arm: inertial swing")],
        default="kinematic",
    )
    hands: bpy.props.EnumProperty(
        name="Hands", items=[("ALL", "All", ""), ("left", "Left", ""), ("right", "Right", "")], default="ALL"
    )
    use_scene_range: bpy.props.BoolProperty(name="Scene Frame Range", default=True)
    frame_start: IntProperty(name="Start", default=1)
    frame_end: IntProperty(name="End", default=250)
    preroll: bpy.props.FloatProperty(name="Pre-roll", default=0.0, min=0.0, max=10.0, unit="TIME_ABSOLUTE",
                                     description="Seconds of simulation holding the first pose (dynamic)")

    _steps = None

    @classmethod
    def poll(cls, context):
        obj = armature(context)
        if obj is None or not editable(obj):
            cls.poll_message_set("Select an editable armature")
            return False
        if not any(h.model_id for h in obj.relaxed_hand.hands):
            cls.poll_message_set("Build a hand first")
            return False
        return True

    def _start(self, context):
        obj = armature(context)
        hands = [h for h in obj.relaxed_hand.hands if h.model_id and self.hands in ("ALL", h.side)]
        if not hands:
            raise RelaxedHandError(f"No built {self.hands.lower()} hand to bake on {obj.name!r}.")
        frames = None if self.use_scene_range else (self.frame_start, self.frame_end)
        return baking.bake_steps(context.scene, obj, hands, self.mode, frames, self.preroll)

    def _report_done(self, report):
        cached = report.get("from_live_cache") or []
        tensed = report.get("tensed") or []
        notes = ([f"{', '.join(cached)} from the live cache"] if cached else []) + \
                ([f"{', '.join(tensed)} under tension"] if tensed else [])
        for line in baking.inside_sentences(report):
            self.report({"WARNING"}, line)
        self.report({"INFO"}, f"Baked {report['mode']} {', '.join(report['hands'])}: {report['keys_written']} keys "
                              f"into {report['action']!r} in {report['seconds']:.2f} s"
                              + (f" ({'; '.join(notes)})." if notes else "."))

    def execute(self, context):
        wm = context.window_manager
        wm.progress_begin(0, 100)
        steps = None
        try:
            steps = self._start(context)
            while True:
                try:
                    wm.progress_update(int(100 * next(steps)))
                except StopIteration as done:
                    report = done.value
                    break
        except Exception as exc:  # the bake cleaned up after itself
            self.report({"ERROR"}, sentence(exc, "bake"))
            return {"CANCELLED"}
        finally:
            if steps is not None:
                steps.close()  # interrupted between steps: its clean-up puts the scene back
            wm.progress_end()
        self._report_done(report)
        return {"FINISHED"}

    def invoke(self, context, event):
        try:
            self._steps = self._start(context)
        except RelaxedHandError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return self._begin(context, "baking", 0.001)

    def modal(self, context, event):
        if event.type == "ESC":
            self._steps.close()  # its clean-up puts the scene back
            self._finish(context)
            self.report({"WARNING"}, "Bake cancelled; nothing was changed.")
            return {"CANCELLED"}
        if event.type != "TIMER":
            return {"RUNNING_MODAL"}
        try:
            for _ in range(8):  # a few frames per tick keeps the UI responsive
                context.window_manager.progress_update(int(100 * next(self._steps)))
        except StopIteration as done:
            self._finish(context)
            self._report_done(done.value)
            return {"FINISHED"}
        except Exception as exc:
            self._steps.close()
            self._finish(context)
            self.report({"ERROR"}, sentence(exc, "bake"))
            return {"CANCELLED"}
        return {"RUNNING_MODAL"}


class RELAXEDHAND_OT_restore_action(bpy.types.Operator):
    """Make the animator's original action active again (the baked one stays in the file)"""

    bl_idname = "relaxed_hand.restore_action"
    bl_label = "Restore Original Action"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        obj = armature(context)
        return obj is not None and editable(obj) and baking.ORIGINAL_KEY in obj.keys()

    def execute(self, context):
        try:
            baking.restore_original(armature(context))
        except RelaxedHandError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


CLASSES = (RELAXEDHAND_OT_bake, RELAXEDHAND_OT_restore_action)
