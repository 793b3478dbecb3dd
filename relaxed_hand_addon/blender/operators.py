"""Operators: detect hands, build (with progress and Esc), reset the rest pose, clear a model."""

import threading

import bpy
from bpy.props import IntProperty

from . import building, hand_cache, live
from ..core.hand.dofs import default_rest_angles
from ..core.errors import RelaxedHandError


def _armature(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == "ARMATURE" else None


def _sentence(exc, doing):
    """What the user reads for an error: our own sentence, or one naming an unexpected failure
    (never a traceback)."""
    if isinstance(exc, RelaxedHandError):
        return str(exc)
    return f"The {doing} failed: {exc or type(exc).__name__}."


def _editable(obj):
    return obj is not None and (obj.library is None or obj.override_library is not None)


class RELAXEDHAND_OT_detect(bpy.types.Operator):
    """Find the hands of the active armature by bone names, or by its shape"""

    bl_idname = "relaxed_hand.detect"
    bl_label = "Detect Hands"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        obj = _armature(context)
        if obj is None:
            cls.poll_message_set("Select an armature")
            return False
        return True

    def execute(self, context):
        obj = _armature(context)
        if not _editable(obj):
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


class _ModalProgress:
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


class RELAXEDHAND_OT_build(_ModalProgress, bpy.types.Operator):
    """Build (tune and sample) the relaxed-hand model of a hand from this rig's own bones"""

    bl_idname = "relaxed_hand.build"
    bl_label = "Build Model"
    bl_options = {"REGISTER", "UNDO"}

    hand_index: IntProperty(name="Hand", default=-1, description="Index of the hand to build; -1 builds all")

    _timer = None
    _thread = None

    @classmethod
    def poll(cls, context):
        obj = _armature(context)
        if obj is None:
            cls.poll_message_set("Select an armature")
            return False
        if not _editable(obj):
            cls.poll_message_set("The armature is linked: make a library override first")
            return False
        return True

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
        obj = _armature(context)
        wm = context.window_manager
        fresh = not len(obj.relaxed_hand.hands)
        try:
            hands = self._targets(obj)
            jobs = [(h, building.prepare(obj, h)) for h in hands]
            wm.progress_begin(0, 100 * len(jobs))
            for n, (hand, job) in enumerate(jobs):
                building.compute(job, progress=lambda f, n=n: wm.progress_update(int(100 * (n + f))))
            for hand, job in jobs:  # only once every hand is computed: all or nothing
                building.store(obj, hand, job)
        except BaseException as exc:  # nothing is kept, whatever stopped the build
            self._forget_fresh(obj, fresh)
            if not isinstance(exc, Exception):
                raise  # KeyboardInterrupt and the like
            self.report({"ERROR"}, _sentence(exc, "build"))
            return {"CANCELLED"}
        finally:
            wm.progress_end()
        hand_cache.clear(obj)
        self.report({"INFO"}, "; ".join(h.status for h, _ in jobs))
        return {"FINISHED"}

    def invoke(self, context, event):
        obj = _armature(context)
        self._fresh = not len(obj.relaxed_hand.hands)
        try:
            hands = self._targets(obj)
            self._jobs = [(h.side, building.prepare(obj, h)) for h in hands]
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
                building.store(obj, by_side[side], job)
        hand_cache.clear(obj)
        self.report({"INFO"}, "; ".join(by_side[s].status for s, _ in self._jobs if s in by_side))
        return {"FINISHED"}


class _OneHandOperator:
    """An operator on one hand (``hand_index``) of the active, editable armature."""

    bl_options = {"REGISTER", "UNDO"}

    hand_index: IntProperty(default=0)

    @classmethod
    def poll(cls, context):
        obj = _armature(context)
        return obj is not None and _editable(obj) and len(obj.relaxed_hand.hands) > 0

    def execute(self, context):
        hands = _armature(context).relaxed_hand.hands
        if not 0 <= self.hand_index < len(hands):
            self.report({"ERROR"}, f"There is no hand number {self.hand_index}.")
            return {"CANCELLED"}
        self.apply(hands[self.hand_index])
        return {"FINISHED"}


class RELAXEDHAND_OT_reset_rest(_OneHandOperator, bpy.types.Operator):
    """Reset the rest pose (set points) of a hand to the paper's values (Neff & Seidel 2006, Table 2)"""

    bl_idname = "relaxed_hand.reset_rest"
    bl_label = "Reset Rest Pose"

    def apply(self, hand):
        import math

        hand.set_points_deg = [math.degrees(a) for a in default_rest_angles()]


class RELAXEDHAND_OT_clear(_OneHandOperator, bpy.types.Operator):
    """Remove a hand's stored model (the rig is left as keyed)"""

    bl_idname = "relaxed_hand.clear"
    bl_label = "Remove Model"

    def apply(self, hand):
        hand.enabled = False
        hand.model_data = b""  # removes its text and clears model_id
        hand.model_fingerprint = ""
        hand.status = "Not built"
        hand_cache.clear()


class RELAXEDHAND_OT_remove_hand(_OneHandOperator, bpy.types.Operator):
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
        hand_cache.clear()


class RELAXEDHAND_OT_clear_cache(_OneHandOperator, bpy.types.Operator):
    """Forget the live dynamic hand's simulated frames (they are simulated again as frames are shown)"""

    bl_idname = "relaxed_hand.clear_cache"
    bl_label = "Clear Cache"
    bl_options = {"REGISTER"}  # the cache is not file data: nothing to undo

    def apply(self, hand):
        from . import sim_cache

        sim_cache.clear(hand.id_data.name, hand.side)
        scene = bpy.context.scene
        if scene is not None and hand.enabled:
            scene.frame_set(scene.frame_current)


CLASSES = (RELAXEDHAND_OT_detect, RELAXEDHAND_OT_build, RELAXEDHAND_OT_reset_rest, RELAXEDHAND_OT_clear,
           RELAXEDHAND_OT_remove_hand, RELAXEDHAND_OT_clear_cache)



class RELAXEDHAND_OT_bake(_ModalProgress, bpy.types.Operator):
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
        obj = _armature(context)
        if obj is None or not _editable(obj):
            cls.poll_message_set("Select an editable armature")
            return False
        if not any(h.model_id for h in obj.relaxed_hand.hands):
            cls.poll_message_set("Build a hand first")
            return False
        return True

    def _start(self, context):
        from . import baking

        obj = _armature(context)
        hands = [h for h in obj.relaxed_hand.hands if h.model_id and self.hands in ("ALL", h.side)]
        if not hands:
            raise RelaxedHandError(f"No built {self.hands.lower()} hand to bake on {obj.name!r}.")
        frames = None if self.use_scene_range else (self.frame_start, self.frame_end)
        return baking.bake_steps(context.scene, obj, hands, self.mode, frames, self.preroll)

    def _report_done(self, report):
        cached = report.get("from_live_cache") or []
        self.report({"INFO"}, f"Baked {report['mode']} {', '.join(report['hands'])}: {report['keys_written']} keys "
                              f"into {report['action']!r} in {report['seconds']:.2f} s"
                              + (f" ({', '.join(cached)} from the live cache)." if cached else "."))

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
            self.report({"ERROR"}, _sentence(exc, "bake"))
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
            self.report({"ERROR"}, _sentence(exc, "bake"))
            return {"CANCELLED"}
        return {"RUNNING_MODAL"}


class RELAXEDHAND_OT_restore_action(bpy.types.Operator):
    """Make the animator's original action active again (the baked one stays in the file)"""

    bl_idname = "relaxed_hand.restore_action"
    bl_label = "Restore Original Action"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        from .baking import ORIGINAL_KEY

        obj = _armature(context)
        return obj is not None and _editable(obj) and ORIGINAL_KEY in obj.keys()

    def execute(self, context):
        from . import baking

        try:
            baking.restore_original(_armature(context))
        except RelaxedHandError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        return {"FINISHED"}


CLASSES = CLASSES + (RELAXEDHAND_OT_bake, RELAXEDHAND_OT_restore_action)

register, unregister = bpy.utils.register_classes_factory(CLASSES)
