"""Building: detect hands, build (with progress and Esc), reset the rest pose, remove a model or a hand."""

import threading

import bpy
from bpy.props import IntProperty

from . import building
from ..common import built_hands
from ..common.operator_base import ModalProgress, OneHandOperator, armature, editable, polled_armature, sentence
from ...core.hand.dofs import default_rest_angles
from ...core.errors import RelaxedHandError


class RELAXEDHAND_OT_detect(bpy.types.Operator):
    """Find the hands of the active armature by bone names, or by its shape"""

    bl_idname = "relaxed_hand.detect"
    bl_label = "Detect Hands"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return polled_armature(cls, context) is not None

    def execute(self, context):
        obj = armature(context)
        if not editable(obj):
            self.report({"ERROR"}, f"The armature {obj.name!r} is linked and cannot be changed; make a library override first.")
            return {"CANCELLED"}
        try:
            found = building.detect_into(obj)
        except RelaxedHandError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        parts = []
        for m in found:
            text = f"{m.side} hand at {m.hand!r} ({m.source})"
            if m.skipped:
                text += f", skipped {', '.join(m.skipped)}"
            parts.append(text)
        self.report({"INFO"}, "Found " + "; ".join(parts) + ".")
        return {"FINISHED"}


class RELAXEDHAND_OT_build(ModalProgress, bpy.types.Operator):
    """Build (tune and sample) the relaxed-hand model of a hand from this rig's own bones"""

    bl_idname = "relaxed_hand.build"
    bl_label = "Build Model"
    bl_options = {"REGISTER", "UNDO"}

    hand_index: IntProperty(name="Hand", default=-1, description="Index of the hand to build; -1 builds all")

    _timer = None
    _thread = None

    @classmethod
    def poll(cls, context):
        return polled_armature(cls, context, must_edit=True) is not None

    def _targets(self, obj):
        if not len(obj.relaxed_hand.hands):
            building.detect_into(obj)
        hands = list(obj.relaxed_hand.hands)
        if self.hand_index >= 0:
            if self.hand_index >= len(hands):
                raise RelaxedHandError(f"There is no hand number {self.hand_index} on {obj.name!r}.")
            hands = [hands[self.hand_index]]
        return hands

    @staticmethod
    def _forget_fresh(obj, fresh):
        """Undo the detection this call made itself, so a failed build leaves the file as it was."""
        if fresh and obj is not None and bpy.data.objects.get(obj.name) == obj:
            obj.relaxed_hand.hands.clear()

    def execute(self, context):
        obj = armature(context)
        wm = context.window_manager
        fresh = not len(obj.relaxed_hand.hands)
        try:
            hands = self._targets(obj)
            jobs = [(h, building.new_job(obj, h)) for h in hands]
            wm.progress_begin(0, 100 * len(jobs))
            for n, (hand, job) in enumerate(jobs):
                building.compute(job, progress=lambda f, n=n: wm.progress_update(int(100 * (n + f))))
            for hand, job in jobs:  # only once every hand is computed: all or nothing
                building.save_model(obj, hand, job)
        except BaseException as exc:  # nothing is kept, whatever stopped the build
            self._forget_fresh(obj, fresh)
            if not isinstance(exc, Exception):
                raise  # KeyboardInterrupt and the like
            self.report({"ERROR"}, sentence(exc, "build"))
            return {"CANCELLED"}
        finally:
            wm.progress_end()
        built_hands.forget(obj)
        self.report({"INFO"}, "; ".join(h.status for h, _ in jobs))
        return {"FINISHED"}

    def invoke(self, context, event):
        obj = armature(context)
        self._fresh = not len(obj.relaxed_hand.hands)
        try:
            hands = self._targets(obj)
            self._jobs = [(h.side, building.new_job(obj, h)) for h in hands]
        except RelaxedHandError as exc:
            self._forget_fresh(obj, self._fresh)
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self._cancel = threading.Event()
        self._progress = [0.0]
        self._error = []

        def work():
            try:
                for n, (_, job) in enumerate(self._jobs):
                    building.compute(
                        job,
                        progress=lambda f, n=n: self._progress.__setitem__(0, (n + f) / len(self._jobs)),
                        cancelled=self._cancel.is_set,
                    )
            except building.Cancelled:
                self._error.append(None)
            except Exception as exc:  # reported on the main thread
                self._error.append(str(exc) or type(exc).__name__)

        self._thread = threading.Thread(target=work, daemon=True)
        self._thread.start()
        return self._begin(context, "building", 0.1)

    def modal(self, context, event):
        if event.type == "ESC":
            self._cancel.set()
        if event.type != "TIMER":
            return {"RUNNING_MODAL"}
        context.window_manager.progress_update(int(100 * self._progress[0]))
        if self._thread.is_alive():
            return {"RUNNING_MODAL"}
        self._finish(context)
        if self._error:
            self._forget_fresh(bpy.data.objects.get(self._jobs[0][1].object_name), self._fresh)
            if self._error[0] is None:
                self.report({"WARNING"}, "Build cancelled; nothing was changed.")
            else:
                self.report({"ERROR"}, self._error[0])
            return {"CANCELLED"}
        obj = bpy.data.objects.get(self._jobs[0][1].object_name)
        if obj is None:
            self.report({"ERROR"}, "The armature was deleted during the build.")
            return {"CANCELLED"}
        by_side = {h.side: h for h in obj.relaxed_hand.hands}
        for side, job in self._jobs:
            if side in by_side:
                building.save_model(obj, by_side[side], job)
        built_hands.forget(obj)
        self.report({"INFO"}, "; ".join(by_side[s].status for s, _ in self._jobs if s in by_side))
        return {"FINISHED"}


class RELAXEDHAND_OT_reset_rest(OneHandOperator, bpy.types.Operator):
    """Reset the rest pose (set points) of a hand to the paper's values (Neff & Seidel 2006, Table 2)"""

    bl_idname = "relaxed_hand.reset_rest"
    bl_label = "Reset Rest Pose"

    def apply(self, hand):
        import math

        hand.set_points_deg = [math.degrees(a) for a in default_rest_angles()]


class RELAXEDHAND_OT_clear(OneHandOperator, bpy.types.Operator):
    """Remove a hand's stored model (the rig is left as keyed)"""

    bl_idname = "relaxed_hand.clear"
    bl_label = "Remove Model"

    def apply(self, hand):
        hand.enabled = False
        hand.model_data = b""  # removes its text and clears model_id
        hand.model_fingerprint = ""
        hand.status = "Not built"
        built_hands.forget()


class RELAXEDHAND_OT_remove_hand(OneHandOperator, bpy.types.Operator):
    """Remove a hand from the list, with its stored model (Detect Hands finds it again)"""

    bl_idname = "relaxed_hand.remove_hand"
    bl_label = "Remove Hand"

    def apply(self, hand):
        obj = hand.id_data
        if hand.enabled:
            hand.enabled = False  # puts the animator's pose back
        hand.model_data = b""  # removes its text
        settings = obj.relaxed_hand
        index = next(i for i, h in enumerate(settings.hands) if h == hand)
        settings.hands.remove(index)
        settings.active = min(settings.active, max(len(settings.hands) - 1, 0))
        built_hands.forget()


CLASSES = (RELAXEDHAND_OT_detect, RELAXEDHAND_OT_build, RELAXEDHAND_OT_reset_rest, RELAXEDHAND_OT_clear,
           RELAXEDHAND_OT_remove_hand)
