"""Live mode: forget a dynamic hand's simulated frames."""

import bpy

from ..common.operator_base import OneHandOperator


class RELAXEDHAND_OT_clear_cache(OneHandOperator, bpy.types.Operator):
    """Forget the live dynamic hand's simulated frames (they are simulated again as frames are shown)"""

    bl_idname = "relaxed_hand.clear_cache"
    bl_label = "Clear Cache"
    bl_options = {"REGISTER"}  # the cache is not file data: nothing to undo

    def apply(self, hand):
        from . import simulation_cache

        simulation_cache.clear(hand.id_data, hand.side)
        scene = bpy.context.scene
        if scene is not None and hand.enabled:
            scene.frame_set(scene.frame_current)


CLASSES = (RELAXEDHAND_OT_clear_cache,)
