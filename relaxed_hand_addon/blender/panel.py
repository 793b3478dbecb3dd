"""The N-panel: 3D View > Sidebar > Relaxed Hand."""

import bpy

from .building import model_label, settings_differ
from .hand_cache import cached_state
from .properties import DOF_LABELS, MAPPING_FIELDS


class VIEW3D_PT_relaxed_hand(bpy.types.Panel):
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Relaxed Hand"
    bl_label = "Relaxed Hand"

    def draw(self, context):
        layout = self.layout
        obj = context.active_object
        if obj is None or obj.type != "ARMATURE":
            layout.label(text="Select an armature", icon="INFO")
            return
        settings = obj.relaxed_hand
        row = layout.row(align=True)
        row.operator("relaxed_hand.detect", icon="VIEWZOOM")
        row.operator("relaxed_hand.build", text="Build All", icon="PHYSICS").hand_index = -1
        row = layout.row(align=True)
        row.operator("relaxed_hand.bake", icon="REC")
        row.operator("relaxed_hand.restore_action", text="", icon="LOOP_BACK")
        if obj.library is not None and obj.override_library is None:
            layout.label(text="Linked armature: make a library override to edit", icon="LIBRARY_DATA_DIRECT")
        for index, hand in enumerate(settings.hands):
            box = layout.box()
            head = box.row()
            head.label(text=f"{hand.side.title()} hand", icon="VIEW_PAN")
            head.prop(hand, "enabled", text="Passive hand", toggle=True)
            head.operator("relaxed_hand.remove_hand", text="", icon="X").hand_index = index
            box.label(text=hand.status)
            state = cached_state(obj, hand)
            if state is not None:
                differ = settings_differ(hand, state[0].hand)
                if differ:
                    box.label(text=differ, icon="INFO")
            if hand.last_error:
                box.label(text=hand.last_error, icon="ERROR")
            col = box.column(align=True)
            col.prop(hand, "influence")
            col.prop(hand, "additive")
            col = box.column(align=True)
            col.label(text="Stiffness scale")
            row = col.row(align=True)
            row.prop(hand, "stiffness_wrist")
            row.prop(hand, "stiffness_thumb")
            row.prop(hand, "stiffness_fingers")
            col = box.column(align=True)
            col.prop(hand, "passive_model")
            sub = col.row()
            sub.active = hand.passive_model == "physiological"
            sub.prop(hand, "tenodesis")
            box.prop(hand, "grid_step")
            row = box.row(align=True)
            row.operator("relaxed_hand.build", text="Rebuild" if hand.model_id else "Build",
                         icon="FILE_REFRESH").hand_index = index
            row.operator("relaxed_hand.clear", text="", icon="TRASH").hand_index = index
            box.prop(hand, "show_rest", icon="TRIA_DOWN" if hand.show_rest else "TRIA_RIGHT", emboss=False)
            if hand.show_rest:
                col = box.column(align=True)
                for i, label in enumerate(DOF_LABELS):
                    col.prop(hand, "set_points_deg", index=i, text=label)
                col.operator("relaxed_hand.reset_rest", text="Reset to Paper").hand_index = index
            box.prop(hand, "show_mapping", icon="TRIA_DOWN" if hand.show_mapping else "TRIA_RIGHT", emboss=False)
            if hand.show_mapping:
                col = box.column(align=True)
                col.prop(hand, "manual_mapping")
                for field in MAPPING_FIELDS:
                    col.prop_search(hand, f"bone_{field}", obj.data, "bones", text=field.replace("_", " "))


CLASSES = (VIEW3D_PT_relaxed_hand,)

register, unregister = bpy.utils.register_classes_factory(CLASSES)
