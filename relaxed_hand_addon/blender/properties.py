"""Blender properties: per armature object, a list of hands with their settings and stored model."""

import math

import bpy
from bpy.props import (
    BoolProperty,
    CollectionProperty,
    EnumProperty,
    FloatProperty,
    FloatVectorProperty,
    IntProperty,
    PointerProperty,
    StringProperty,
)

from ..core import DOF_NAMES, N_DOF
from ..core.hand.dofs import default_rest_angles
from ..core.physics.muscles import HOLD_GROUPS
from ..rig.mapping import DIGITS, SEGMENTS
from .live import handlers as live

MAPPING_FIELDS = ("forearm", "hand", *(f"{d}_{i + 1}" for d in DIGITS for i in range(SEGMENTS)))


def _toggle_update(self, context):
    live.on_toggle(self, context)


def _mode_update(self, context):
    live.on_mode_change(self, context)


def _default_set_points_deg():
    return [math.degrees(a) for a in default_rest_angles()]


class RelaxedHandHand(bpy.types.PropertyGroup):
    """One hand of an armature."""

    side: EnumProperty(name="Side", description="Which hand this is",
                       items=[("left", "Left", "The character's left hand"), ("right", "Right", "The character's right hand")],
                       default="right")
    enabled: BoolProperty(
        name="Passive hand",
        description="Drive this hand's wrist and fingers from the forearm's orientation (kinematic model)",
        default=False,
        update=_toggle_update,
    )
    live_mode: EnumProperty(
        name="Mode",
        description="How the live hand follows the arm",
        items=[("KINEMATIC", "Kinematic", "The relaxed pose of each frame's forearm orientation, looked up: instant, "
                                          "no inertia"),
               ("DYNAMIC", "Dynamic", "The hand simulated from frame to frame, with inertia: it swings as the arm "
                                      "moves and settles when it stops (the same physics as a dynamic bake); "
                                      "frames are cached as they are simulated")],
        default="KINEMATIC",
        update=_mode_update,
    )
    influence: FloatProperty(
        name="Influence",
        description="0 = exactly the animator's pose, 1 = fully relaxed",
        default=1.0,
        min=0.0,
        max=1.0,
        subtype="FACTOR",
        options={"ANIMATABLE"},
    )
    tension: FloatProperty(
        name="Tension",
        description="0 = relaxed; 1 = the muscles hold the animator's keyed hand pose, sagging a little under "
                    "gravity. Key it: a release from 1 to 0 falls into the relaxed pose with the measured timing",
        default=0.0,
        min=0.0,
        max=1.0,
        subtype="FACTOR",
        options={"ANIMATABLE"},
        update=_mode_update,
    )
    hold: FloatVectorProperty(
        name="Hold",
        description="How much of the tension each part takes: wrist, thumb, index, middle, ring, little "
                    "(0 = that part hangs relaxed while the rest is held)",
        size=len(HOLD_GROUPS),
        default=(1.0,) * len(HOLD_GROUPS),
        min=0.0,
        max=1.0,
        subtype="NONE",
        options={"ANIMATABLE"},
        update=_mode_update,
    )
    additive: BoolProperty(
        name="Additive",
        description="Add the gravity deflection onto the animator's pose instead of replacing it",
        default=False,
    )
    stiffness_wrist: FloatProperty(name="Wrist", default=1.0, min=0.05, max=100.0, soft_max=5.0,
                                   description="Stiffness scale of the wrist (the paper found the fully relaxed wrist too loose for fast raises)")
    stiffness_thumb: FloatProperty(name="Thumb", default=1.0, min=0.05, max=100.0, soft_max=5.0,
                                   description="Stiffness scale of the thumb's joints (applies at the next build)")
    stiffness_fingers: FloatProperty(name="Fingers", default=1.0, min=0.05, max=100.0, soft_max=5.0,
                                     description="Stiffness scale of the fingers' joints (applies at the next build)")
    set_points_deg: FloatVectorProperty(
        name="Rest pose",
        description="Set points (rest pose without gravity), degrees, in DOF order",
        size=N_DOF,
        default=_default_set_points_deg(),
    )
    passive_model: EnumProperty(
        name="Passive model",
        description="How the joints resist gravity (applies at the next build)",
        items=[("physiological", "Physiological",
                "Measured passive stiffness, soft about the rest angle and stiffening toward the range ends: "
                "one relaxed pose at every forearm orientation (default)"),
               ("paper", "Paper 2006",
                "Neff & Seidel 2006's linear springs: softer, bistable with the palm up and the forearm raised")],
        default="physiological",
    )
    tenodesis: BoolProperty(
        name="Tenodesis",
        description="The fingers curl as the wrist extends and open as it flexes (Su et al. 2005; "
                    "physiological model; applies at the next build)",
        default=True,
    )
    grid_step: EnumProperty(
        name="Grid",
        description="Spacing of the sampled orientation grid: finer is smoother, coarser builds faster",
        items=[("1", "1\u00b0", ""), ("2", "2\u00b0", "The paper's finest spacing (default)"), ("3", "3\u00b0", ""),
               ("5", "5\u00b0", ""), ("6", "6\u00b0", "The paper's coarsest spacing"), ("10", "10\u00b0", "Preview")],
        default="2",
    )
    # Bone mapping: filled by detection, editable (a manual mapping overrides detection).
    manual_mapping: BoolProperty(name="Manual mapping", default=False,
                                 description="Use the bones below instead of detecting them")
    # The stored model (the core's model file, in a hidden text; see model_data below),
    # its key and what it was built from.
    model_text: PointerProperty(type=bpy.types.Text, options={"HIDDEN"}, override={"LIBRARY_OVERRIDABLE"})
    model_fingerprint: StringProperty(options={"HIDDEN"})
    model_id: StringProperty(options={"HIDDEN"}, description="SHA-1 of the stored model: its key and cache key")
    snapshot: StringProperty(options={"HIDDEN"})
    status: StringProperty(name="Status", default="Not built", description="What the stored model is and how it was built")
    last_error: StringProperty(name="Last error", default="", description="The last thing that went wrong, in one sentence")

    @property
    def model_data(self):
        """The stored model file's bytes (b"" before a build); see :mod:`model_store`."""
        from .common import model_store

        return model_store.read_blob(self)

    @model_data.setter
    def model_data(self, blob):
        from .common import model_store

        model_store.write_blob(self, blob)


for _field in MAPPING_FIELDS:
    RelaxedHandHand.__annotations__[f"bone_{_field}"] = StringProperty(
        name=_field.replace("_", " ").title(),
        description=f"The bone mapped as the {_field.replace('_', ' ')} (filled by Detect Hands; edit with Manual mapping)")


COLLIDER_SHAPES = (
    ("AUTO", "Auto", "A mesh: its convex hull (a flat one: a thin box); an empty: its display shape"),
    ("PLANE", "Plane", "The object's XY plane through its origin, free space on its +Z side (an endless floor)"),
    ("BOX", "Box", "The object's bounding box"),
    ("SPHERE", "Sphere", "The sphere about its bounding box's centre that holds it"),
    ("CAPSULE", "Capsule", "A capsule along the bounding box's longest side (a thigh, an arm, an armrest)"),
    ("HULL", "Convex hull", "The convex hull of the mesh (a concave object: several objects, one per convex part)"),
)


class RelaxedHandCollider(bpy.types.PropertyGroup):
    """A scene object the armature's hands rest on (in both modes, bakes and live)."""

    object: PointerProperty(type=bpy.types.Object, name="Object",
                            description="The object the hands rest on; it follows its animation")
    shape: EnumProperty(name="Shape", description="The primitive the object collides as", items=COLLIDER_SHAPES,
                        default="AUTO")


class RelaxedHandSettings(bpy.types.PropertyGroup):
    hands: CollectionProperty(type=RelaxedHandHand, name="Hands", description="The armature's hands")
    active: IntProperty(default=0, name="Active hand", description="The hand the panel shows")
    colliders: CollectionProperty(type=RelaxedHandCollider, name="Colliders",
                                  description="What the armature's hands rest on (a table, a chair, the body)")


CLASSES = (RelaxedHandHand, RelaxedHandCollider, RelaxedHandSettings)


DOF_LABELS = tuple(n.replace("_", " ") for n in DOF_NAMES)
