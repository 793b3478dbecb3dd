"""The N-panel: 3D View > Sidebar > Relaxed Hand, laid out as Blender's own panels are.

The main panel lists the armature's hands (a UI list, as Blender lists vertex groups or bone
collections) and shows the active hand's settings in property-split columns; sub-panels
(``bl_parent_id``) hold its live preview and cache, rest pose, bones, and the bake.
"""

import bpy

from .live import resting, simulation_cache
from .build.building import settings_differ
from .common.built_hands import cached
from ..core.physics.muscles import HOLD_GROUPS
from .properties import DOF_LABELS, MAPPING_FIELDS


def _armature(context):
    obj = context.active_object
    return obj if obj is not None and obj.type == "ARMATURE" else None


def _active_hand(context):
    obj = _armature(context)
    if obj is None or not len(obj.relaxed_hand.hands):
        return obj, None, -1
    settings = obj.relaxed_hand
    index = min(max(settings.active, 0), len(settings.hands) - 1)
    return obj, settings.hands[index], index


class RELAXEDHAND_UL_hands(bpy.types.UIList):
    """The armature's hands: side, live toggle and whether a model is built."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_property, index=0, flt_flag=0):
        row = layout.row(align=True)
        row.label(text=f"{item.side.title()} hand", icon="VIEW_PAN")
        row.label(text="" if item.model_id else "Not built", icon="CHECKMARK" if item.model_id else "ERROR")
        row.prop(item, "enabled", text="", icon="HIDE_OFF" if item.enabled else "HIDE_ON", emboss=False)


class _Panel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Relaxed Hand"


class VIEW3D_PT_relaxed_hand(_Panel, bpy.types.Panel):
    bl_label = "Relaxed Hand"

    def draw(self, context):
        layout = self.layout
        obj = _armature(context)
        if obj is None:
            layout.label(text="Select an armature", icon="INFO")
            return
        settings = obj.relaxed_hand
        row = layout.row(align=True)
        row.operator("relaxed_hand.detect", icon="VIEWZOOM")
        row.operator("relaxed_hand.build", text="Build All", icon="PHYSICS").hand_index = -1
        if obj.library is not None and obj.override_library is None:
            layout.label(text="Linked armature: make a library override to edit", icon="LIBRARY_DATA_DIRECT")
        if not len(settings.hands):
            layout.label(text="No hands yet: Detect Hands finds them", icon="INFO")
            return
        row = layout.row()
        row.template_list("RELAXEDHAND_UL_hands", "", settings, "hands", settings, "active", rows=2)
        obj, hand, index = _active_hand(context)
        col = row.column(align=True)
        col.operator("relaxed_hand.remove_hand", text="", icon="X").hand_index = index
        layout.label(text=hand.status)
        state = cached(obj, hand)
        if state is not None:
            differ = settings_differ(hand, state[0].hand)
            if differ:
                layout.label(text=differ, icon="INFO")
        if hand.last_error:
            layout.label(text=hand.last_error, icon="ERROR")
        layout.use_property_split = True
        layout.use_property_decorate = False
        col = layout.column()
        col.prop(hand, "passive_model")
        sub = col.row()
        sub.active = hand.passive_model == "physiological"
        sub.prop(hand, "tenodesis")
        col.prop(hand, "grid_step")
        col = layout.column(align=True, heading="Stiffness")
        col.prop(hand, "stiffness_wrist")
        col.prop(hand, "stiffness_thumb")
        col.prop(hand, "stiffness_fingers")
        row = layout.row(align=True)
        row.use_property_split = False
        row.operator("relaxed_hand.build", text="Rebuild" if hand.model_id else "Build",
                     icon="FILE_REFRESH").hand_index = index
        row.operator("relaxed_hand.clear", text="", icon="TRASH").hand_index = index


def _split(layout, context):
    """(``layout`` set to Blender's property split, the armature, its active hand, the hand's
    index): how every hand sub-panel starts drawing."""
    layout.use_property_split = True
    layout.use_property_decorate = False
    return (layout, *_active_hand(context))


class _HandSubPanel(_Panel):
    bl_parent_id = "VIEW3D_PT_relaxed_hand"

    @classmethod
    def poll(cls, context):
        return _active_hand(context)[1] is not None


class VIEW3D_PT_relaxed_hand_live(_HandSubPanel, bpy.types.Panel):
    bl_label = "Passive Hand"

    def draw_header(self, context):
        _, hand, _ = _active_hand(context)
        self.layout.prop(hand, "enabled", text="")

    def draw(self, context):
        layout, obj, hand, index = _split(self.layout, context)
        col = layout.column()
        col.prop(hand, "live_mode")
        col.prop(hand, "influence")
        col.prop(hand, "additive")
        col.prop(hand, "tension")
        hold = layout.column(heading="Hold", align=True)
        for i, group in enumerate(HOLD_GROUPS):
            hold.prop(hand, "hold", index=i, text=group.title())
        if hand.live_mode != "DYNAMIC":
            return
        cache = simulation_cache.existing(obj, hand)
        box = layout.box()
        if cache is None or not cache.states:
            box.label(text="Cache empty: frames are simulated as they are shown", icon="INFO")
        else:
            scene = context.scene
            runs = cache.ranges()
            text = ", ".join(f"{a}-{b}" if a != b else f"{a}" for a, b in runs[:4]) + (" ..." if len(runs) > 4 else "")
            whole = cache.complete(scene.frame_start, scene.frame_end)
            box.label(text=f"Cached frames {text}", icon="CHECKMARK" if whole else "TIME")
            if whole:
                box.label(text="Complete: a dynamic bake writes these frames as they are")
            if cache.note:
                box.label(text=cache.note, icon="INFO")
        box.operator("relaxed_hand.clear_cache", icon="TRASH").hand_index = index


class VIEW3D_PT_relaxed_hand_rest(_HandSubPanel, bpy.types.Panel):
    bl_label = "Rest Pose"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout, _, hand, index = _split(self.layout, context)
        col = layout.column(align=True)
        for i, label in enumerate(DOF_LABELS):
            col.prop(hand, "set_points_deg", index=i, text=label)
        layout.operator("relaxed_hand.reset_rest", text="Reset to Paper").hand_index = index


class VIEW3D_PT_relaxed_hand_bones(_HandSubPanel, bpy.types.Panel):
    bl_label = "Bones"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout, obj, hand, _ = _split(self.layout, context)
        layout.prop(hand, "manual_mapping")
        col = layout.column(align=True)
        col.enabled = hand.manual_mapping
        for field in MAPPING_FIELDS:
            col.prop_search(hand, f"bone_{field}", obj.data, "bones", text=field.replace("_", " ").title())


class _ArmatureSubPanel(_Panel):
    """A sub-panel of an armature with hands (its settings are the armature's, not a hand's)."""

    bl_parent_id = "VIEW3D_PT_relaxed_hand"

    @classmethod
    def poll(cls, context):
        obj = _armature(context)
        return obj is not None and len(obj.relaxed_hand.hands) > 0


class VIEW3D_PT_relaxed_hand_bake(_ArmatureSubPanel, bpy.types.Panel):
    bl_label = "Bake"

    def draw(self, context):
        layout = self.layout
        obj = _armature(context)
        row = layout.row(align=True)
        row.operator("relaxed_hand.bake", icon="REC")
        row.operator("relaxed_hand.restore_action", text="", icon="LOOP_BACK")
        for h in obj.relaxed_hand.hands:
            cache = simulation_cache.existing(obj, h) if h.enabled and h.live_mode == "DYNAMIC" else None
            if cache is not None and cache.complete(context.scene.frame_start, context.scene.frame_end):
                layout.label(text=f"{h.side.title()} hand: a dynamic bake writes the live cache", icon="CHECKMARK")


class VIEW3D_PT_relaxed_hand_contact(_ArmatureSubPanel, bpy.types.Panel):
    bl_label = "Contact"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = self.layout
        obj = _armature(context)
        layout.label(text="What the hands rest on, in every mode", icon="INFO")
        for i, entry in enumerate(obj.relaxed_hand.colliders):
            row = layout.row(align=True)
            row.prop(entry, "object", text="")
            row.prop(entry, "shape", text="")
            row.operator("relaxed_hand.remove_collider", text="", icon="X").index = i
        row = layout.row(align=True)
        row.operator("relaxed_hand.add_collider", icon="ADD")
        row.operator("relaxed_hand.add_body_colliders", icon="ARMATURE_DATA")
        for h in obj.relaxed_hand.hands:
            said = resting.note(obj, h) if h.enabled and h.live_mode != "DYNAMIC" else ""
            if said:
                layout.label(text=f"{h.side.title()} hand: {said}", icon="INFO")


CLASSES = (RELAXEDHAND_UL_hands, VIEW3D_PT_relaxed_hand, VIEW3D_PT_relaxed_hand_live, VIEW3D_PT_relaxed_hand_rest,
           VIEW3D_PT_relaxed_hand_bones, VIEW3D_PT_relaxed_hand_bake, VIEW3D_PT_relaxed_hand_contact)
