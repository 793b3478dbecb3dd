"""Contact: add and remove the objects the armature's hands rest on."""

import bpy
from bpy.props import IntProperty

from ..common.operator_base import ArmatureEditOperator, armature


class RELAXEDHAND_OT_add_collider(ArmatureEditOperator, bpy.types.Operator):
    """Add the selected meshes and empties as colliders of the active armature (with nothing
    selected, an empty slot to pick an object into)"""

    bl_idname = "relaxed_hand.add_collider"
    bl_label = "Add Collider"
    def execute(self, context):
        obj = armature(context)
        have = {c.object for c in obj.relaxed_hand.colliders if c.object is not None}
        picked = [o for o in context.selected_objects if o != obj and o.type in ("MESH", "EMPTY") and o not in have]
        for o in picked or [None]:
            entry = obj.relaxed_hand.colliders.add()
            if o is not None:
                entry.object = o
        return {"FINISHED"}


class RELAXEDHAND_OT_remove_collider(ArmatureEditOperator, bpy.types.Operator):
    """Remove this collider from the armature's list (the object itself stays)"""

    bl_idname = "relaxed_hand.remove_collider"
    bl_label = "Remove Collider"
    index: IntProperty(default=-1, options={"HIDDEN", "SKIP_SAVE"})

    def execute(self, context):
        colliders = armature(context).relaxed_hand.colliders
        if not 0 <= self.index < len(colliders):
            self.report({"ERROR"}, f"There is no collider {self.index} to remove.")
            return {"CANCELLED"}
        colliders.remove(self.index)
        return {"FINISHED"}


class RELAXEDHAND_OT_add_body_colliders(ArmatureEditOperator, bpy.types.Operator):
    """Add capsules on the character's thighs, hips, torso, head and other arm, parented to their
    bones and sized from the skinned mesh (or the bones' proportions), as colliders"""

    bl_idname = "relaxed_hand.add_body_colliders"
    bl_label = "Add Body Colliders"
    def execute(self, context):
        from ...core.errors import RelaxedHandError
        from .body import add_body_colliders

        obj = armature(context)
        try:
            made = add_body_colliders(obj)
        except RelaxedHandError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        context.view_layer.objects.active = obj
        self.report({"INFO"}, f"Added {len(made)} body collider(s)" + (f": {', '.join(made)}." if made else "."))
        return {"FINISHED"}


CLASSES = (RELAXEDHAND_OT_add_collider, RELAXEDHAND_OT_remove_collider, RELAXEDHAND_OT_add_body_colliders)
