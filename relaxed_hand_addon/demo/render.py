"""The demo's picture (like the paper's Fig. 3, close up): one hand per tile, one row per model.

Rows: the animator's rest pose, the paper's passive model, the physiological
model; columns: frames of the sample where the hand hangs, is palm down, palm
up, and raised palm up.  Each column has its own orthographic camera framed on
the hand (the union of its poses in every row, so the rows compare at one
scale), looking along the hand's side so the fingers' curl shows, world up
kept up so gravity points down in every tile; the rows and columns titled on the picture, the
hand shown with a smooth skin built over its bones (:class:`SmoothSkin`).  Rendered with Cycles on the
CPU at low samples, which works headless with the pip bpy on a machine
without a GPU.
"""

import os
import tempfile

import numpy as np

# Frames of samples/gesture.blend: hanging, palm down, palm up, raised palm up (twice:
# the frames where the paper's kinematic and dynamic bakes disagree).
FRAMES = (1, 55, 105, 126, 136)
COLUMN_TITLES = {1: "Hanging", 55: "Palm down", 105: "Palm up", 126: "Raised, palm up", 136: "Raised, turning"}
ROW_TITLES = {"rest": "Animator's rest pose", "paper": "Paper 2006 model", "physiological": "Physiological model"}
LABEL_PIXELS = 44  # the height of the column titles' strip
ROW_LABEL_PIXELS = 190  # the width of the row titles' strip
KEY_LIGHT_W_PER_M2 = 25.0  # the demo key light's power over the square of its distance to the hand
TILE_PIXELS = 240
FILL = 0.72  # share of the tile the hand's bones span (the mesh reaches past them)


def _render(scene, path):
    import bpy

    scene.render.filepath = path
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(path)
    try:
        w, h = img.size
        px = np.empty(w * h * 4, dtype=np.float32)
        img.pixels.foreach_get(px)
        return px.reshape(h, w, 4)
    finally:
        bpy.data.images.remove(img)


def _hand_points(obj, bones):
    """World heads and tails (N,3) of the named bones of the evaluated armature."""
    import bpy

    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    M = np.array(ev.matrix_world)
    pts = []
    for name in bones:
        pb = ev.pose.bones.get(name)
        if pb is None:
            continue
        for p in (pb.head, pb.tail):
            pts.append(M[:3, :3] @ np.array(p) + M[:3, 3])
    return np.array(pts)


def _camera_frame(points, knuckles, towards):
    """(location, rotation matrix (3,3), ortho scale) of a camera looking at ``points`` along
    the knuckle line (the axis the fingers flex about, ``knuckles`` = little to index base),
    from the side that faces ``towards``, world up kept up."""
    centre = 0.5 * (points.min(axis=0) + points.max(axis=0))
    spread = points - centre
    view = knuckles / max(np.linalg.norm(knuckles), 1e-12)
    if np.dot(view, towards - centre) < 0:
        view = -view
    up = np.array([0.0, 0.0, 1.0]) - view * view[2]
    if np.linalg.norm(up) < 1e-6:
        up = np.cross(view, [1.0, 0.0, 0.0])
    up /= np.linalg.norm(up)
    right = np.cross(up, view)
    extent = max(np.ptp(spread @ right), np.ptp(spread @ up))
    R = np.column_stack([right, up, view])  # camera looks down its -Z
    return centre + view * (3.0 * extent + 0.5), R, extent / FILL


def _show(obj, action, bones, scene, frame):
    """``action`` at ``frame``, the hand's bones it does not key at the rig's rest pose (a bone
    no F-curve drives keeps whatever pose it had, here another row's)."""
    from ..blender.common.anim_compat import assign_action

    for name in bones:
        pb = obj.pose.bones.get(name)
        if pb is not None:
            pb.rotation_quaternion = (1.0, 0.0, 0.0, 0.0)
            pb.rotation_euler = (0.0, 0.0, 0.0)
            pb.rotation_axis_angle = (0.0, 0.0, 1.0, 0.0)
    assign_action(obj, action)
    scene.frame_set(frame)


def _camera(scene, name, pixels, samples):
    """(camera object, its data): an orthographic camera made the scene's, and the scene set to
    render square ``pixels`` images with Cycles on the CPU at ``samples``."""
    import bpy

    cam_data = bpy.data.cameras.new(name)
    cam_data.type = "ORTHO"
    cam = bpy.data.objects.new(name, cam_data)
    scene.collection.objects.link(cam)
    render = scene.render
    render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    render.resolution_x = render.resolution_y = pixels
    render.resolution_percentage = 100
    scene.camera = cam
    return cam, cam_data


def _placed(R, location):
    """A mathutils 4x4 matrix of rotation ``R`` (3,3) at ``location`` (3,)."""
    from mathutils import Matrix

    return Matrix(np.column_stack([np.vstack([R, np.zeros((1, 3))]), np.append(location, 1.0)]).tolist())


def model_rows_picture(scene, obj, rows, mapping, path, frames=FRAMES, samples=8, log=print, keep=()):
    """Render ``rows`` [(label, action)] x ``frames`` of the hand ``mapping`` (a HandMapping)
    into one PNG; ``keep``: meshes rendered beside the hand (a table it rests on)."""
    import bpy

    from ..blender.common.anim_compat import assign_action
    from .images import save_png

    active = obj.animation_data.action
    render = scene.render
    saved = (render.engine, render.resolution_x, render.resolution_y, render.resolution_percentage,
             render.filepath, scene.frame_current, scene.camera)
    towards = np.array(saved[6].matrix_world.translation) if saved[6] is not None else np.array([0.0, -5.0, 1.5])
    cam, cam_data = _camera(scene, ".relaxed_hand demo", TILE_PIXELS, samples)
    tmp = tempfile.mkdtemp(prefix="relaxed_hand_render_")
    tiles = {}
    skin = SmoothSkin(scene, obj, mapping, keep=keep)
    studio = Studio(scene)
    try:
        bones = mapping.bones()[1:]
        bases = [mapping.digits[d][0] for d in ("little", "ring", "middle", "index") if mapping.digits.get(d)]
        for f in frames:
            pts = []
            for _, action in rows:
                _show(obj, action, bones, scene, f)
                pts.append(_hand_points(obj, bones))
            base = _hand_points(obj, [bases[0], bases[-1]])
            location, R, scale = _camera_frame(np.concatenate(pts), base[2] - base[0], towards)
            cam.matrix_world = _placed(R, location)
            cam_data.ortho_scale = float(scale)
            cam_data.clip_end = float(8.0 * scale + 10.0)
            studio.follow(location, R, 0.5 * (np.concatenate(pts).min(axis=0) + np.concatenate(pts).max(axis=0)), scale)
            for label, action in rows:
                _show(obj, action, bones, scene, f)
                skin.update()
                tiles[label, f] = _render(scene, os.path.join(tmp, f"{label}_{f}.png"))
            log(f"rendered frame {f}: {', '.join(label for label, _ in rows)}")
        column_titles = label_tiles(scene, [COLUMN_TITLES.get(f, f"frame {f}") for f in frames], TILE_PIXELS,
                                    LABEL_PIXELS)
        row_titles = label_tiles(scene, [ROW_TITLES.get(label, label) for label, _ in rows], ROW_LABEL_PIXELS,
                                 TILE_PIXELS // 3)
    finally:
        studio.close()
        skin.close()
        assign_action(obj, active)
        (render.engine, render.resolution_x, render.resolution_y, render.resolution_percentage,
         render.filepath, frame, scene.camera) = saved
        bpy.data.objects.remove(cam)
        bpy.data.cameras.remove(cam_data)
        scene.frame_set(frame)
    gap = np.ones((TILE_PIXELS, 4, 4), dtype=np.float32)
    white = np.ones((TILE_PIXELS, ROW_LABEL_PIXELS, 4), dtype=np.float32)

    def row_of(cells, height):
        out = [cells[0]]
        for c in cells[1:]:
            out += [np.ones((height, 4, 4), dtype=np.float32), c]
        return np.concatenate(out, axis=1)

    lines = []
    for (label, _), title in zip(rows, row_titles):
        side = white.copy()
        h = title.shape[0]
        top = (TILE_PIXELS - h) // 2
        side[top:top + h] = title
        lines.append(np.concatenate([side, gap, row_of([tiles[label, f] for f in frames], TILE_PIXELS)], axis=1))
    header = np.concatenate([np.ones((LABEL_PIXELS, ROW_LABEL_PIXELS + 4, 4), dtype=np.float32),
                             row_of(column_titles, LABEL_PIXELS)], axis=1)
    spacer = np.ones((4, lines[0].shape[1], 4), dtype=np.float32)
    # Blender images start at the bottom row: the first row goes last, the titles on top.
    stack = [lines[-1]]
    for line in reversed(lines[:-1]):
        stack += [spacer, line]
    stack += [spacer, header]
    save_png(np.concatenate(stack, axis=0), path)
    log(f"picture -> {path}")
    return path


def hand_frames(scene, obj, rows, mapping, frames, samples=6, pixels=200, log=print):
    """{(label, frame): (pixels, pixels, 4) RGBA} renders of the hand ``mapping`` at ``frames``
    for each of ``rows`` [(label, action)], by a camera that follows the hand: centred on it at
    every frame (both rows' poses), one view direction (from the scene's camera at the first
    frame, world up kept up) and one scale for the whole run, so the motion reads as motion."""
    import bpy

    from ..blender.common.anim_compat import assign_action

    active = obj.animation_data.action
    render = scene.render
    saved = (render.engine, render.resolution_x, render.resolution_y, render.resolution_percentage,
             render.filepath, scene.frame_current, scene.camera)
    bones = mapping.bones()[1:]
    centres, extents = {}, []
    towards = np.array(saved[6].matrix_world.translation) if saved[6] is not None else np.array([0.0, -5.0, 1.5])
    try:
        for f in frames:
            pts = []
            for _, action in rows:
                _show(obj, action, bones, scene, f)
                pts.append(_hand_points(obj, bones))
            pts = np.concatenate(pts)
            centres[f] = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
            extents.append(float(np.max(np.ptp(pts, axis=0))))
        first = centres[frames[0]]
        view = (towards - first) / max(np.linalg.norm(towards - first), 1e-12)
        up = np.array([0.0, 0.0, 1.0]) - view * view[2]
        up /= max(np.linalg.norm(up), 1e-12)
        right = np.cross(up, view)
        R = np.column_stack([right, up, view])
        scale = max(extents) / FILL
        cam, cam_data = _camera(scene, ".relaxed_hand animation", pixels, samples)
        cam_data.ortho_scale = float(scale)
        cam_data.clip_end = float(8.0 * scale + 10.0)
        tmp = tempfile.mkdtemp(prefix="relaxed_hand_animation_")
        out = {}
        skin = SmoothSkin(scene, obj, mapping)
        studio = Studio(scene)
        try:
            for f in frames:
                location = centres[f] + view * (3.0 * max(extents) + 0.5)
                cam.matrix_world = _placed(R, location)
                studio.follow(location, R, centres[f], scale)
                for label, action in rows:
                    _show(obj, action, bones, scene, f)
                    skin.update()
                    out[label, f] = _render(scene, os.path.join(tmp, f"{len(out)}.png"))
                log(f"rendered frame {f}")
        finally:
            studio.close()
            skin.close()
            bpy.data.objects.remove(cam)
            bpy.data.cameras.remove(cam_data)
    finally:
        assign_action(obj, active)
        (render.engine, render.resolution_x, render.resolution_y, render.resolution_percentage,
         render.filepath, frame, scene.camera) = saved
        scene.frame_set(frame)
    return out


# The smooth skin's radii, as fractions of the palm's length (a finger's phalanges thin toward
# the tip; the thumb is thicker), and the metaball's threshold.
FINGER_RADII = (0.15, 0.135, 0.12)
THUMB_RADII = (0.19, 0.17, 0.15)
SKIN_THRESHOLD = 0.6
PALM_RADIUS = 0.16


class Studio:
    """A product picture's lighting for the demo's renders: a light, even backdrop (the world's
    colour) and a soft key light above and beside the camera, moved with it (:meth:`follow`);
    the scene's own world colour is put back on :meth:`close`."""

    BACKDROP = (0.78, 0.80, 0.83)

    def __init__(self, scene):
        import bpy

        self.scene = scene
        world = scene.world
        self.world_color = None
        self.background = None
        if world is not None:
            self.world_color = tuple(world.color)
            world.color = self.BACKDROP
            node = world.node_tree.nodes.get("Background") if world.use_nodes and world.node_tree else None
            if node is not None:
                self.background = tuple(node.inputs["Color"].default_value)
                node.inputs["Color"].default_value = (*self.BACKDROP, 1.0)
        self.light_data = bpy.data.lights.new(".relaxed_hand key", type="AREA")
        self.light_data.energy = KEY_LIGHT_W_PER_M2
        self.light = bpy.data.objects.new(".relaxed_hand key", self.light_data)
        scene.collection.objects.link(self.light)

    def follow(self, camera_location, camera_rotation, target, scale):
        """Put the key light up and to the left of a camera at ``camera_location`` with rotation
        ``camera_rotation`` (3,3) looking at ``target``, sized for a view ``scale`` wide."""

        right, up = camera_rotation[:, 0], camera_rotation[:, 1]
        distance = float(np.linalg.norm(np.asarray(camera_location) - target))
        position = target + (np.asarray(camera_location) - target) * 0.7 + (up * 0.8 - right * 0.6) * distance
        back = position - target
        back /= max(np.linalg.norm(back), 1e-12)  # an area light shines along its -Z
        side = np.cross(up, back)
        side /= max(np.linalg.norm(side), 1e-12)
        R = np.column_stack([side, np.cross(back, side), back])
        self.light.matrix_world = _placed(R, position)
        self.light_data.size = float(2.0 * scale)
        self.light_data.energy = float(KEY_LIGHT_W_PER_M2 * distance ** 2)

    def close(self):
        import bpy

        world = self.scene.world
        if world is not None and self.world_color is not None:
            world.color = self.world_color
            node = world.node_tree.nodes.get("Background") if world.use_nodes and world.node_tree else None
            if node is not None and self.background is not None:
                node.inputs["Color"].default_value = self.background
        bpy.data.objects.remove(self.light)
        bpy.data.lights.remove(self.light_data)


class SmoothSkin:
    """A smooth skin over a hand's bones for the demo's pictures: a metaball of one capsule per
    finger segment, an ellipsoid palm and the forearm's distal end, rebuilt from the evaluated
    bones before each render (so it needs no weights, and follows any pose), with the rig's own
    meshes hidden from the render meanwhile.  Nothing of it is saved in a file."""

    def __init__(self, scene, obj, mapping, keep=()):
        import bpy

        self.scene, self.obj, self.mapping = scene, obj, mapping
        self.data = bpy.data.metaballs.new(".relaxed_hand skin")
        self.data.threshold = SKIN_THRESHOLD
        self.skin = bpy.data.objects.new(".relaxed_hand skin", self.data)
        material = bpy.data.materials.new(".relaxed_hand skin")
        material.diffuse_color = (0.80, 0.62, 0.52, 1.0)
        material.use_nodes = True
        bsdf = material.node_tree.nodes.get("Principled BSDF")
        if bsdf is not None:
            bsdf.inputs["Base Color"].default_value = (0.80, 0.58, 0.47, 1.0)
            bsdf.inputs["Roughness"].default_value = 0.55
        self.material = material
        self.data.materials.append(material)
        scene.collection.objects.link(self.skin)
        self.hidden = [o for o in scene.objects if o.type == "MESH" and not o.hide_render and o not in keep]
        for o in self.hidden:
            o.hide_render = True

    def _bone(self, ev, M, name):
        pb = ev.pose.bones[name]
        return M[:3, :3] @ np.array(pb.head) + M[:3, 3], M[:3, :3] @ np.array(pb.tail) + M[:3, 3]

    def update(self):
        """Place the skin on the hand as the scene now poses it."""
        import bpy
        from mathutils import Quaternion, Vector

        ev = self.obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        M = np.array(ev.matrix_world)
        m = self.mapping
        self.data.elements.clear()
        wrist, _ = self._bone(ev, M, m.hand)
        knuckles = [self._bone(ev, M, m.digits[f][0])[0] for f in ("index", "middle", "ring", "little")
                    if m.digits.get(f)]
        palm_end = np.mean(knuckles, axis=0) if knuckles else self._bone(ev, M, m.hand)[1]
        palm_length = float(np.linalg.norm(palm_end - wrist)) or 0.08
        self.data.resolution = self.data.render_resolution = 0.06 * palm_length

        def capsule(a, b, r):
            d = b - a
            length = float(np.linalg.norm(d))
            if length < 1e-9:
                return
            e = self.data.elements.new(type="CAPSULE")
            e.co = Vector(0.5 * (a + b))
            e.radius = r / SKIN_THRESHOLD ** 0.5
            e.size_x = 0.5 * length
            e.rotation = Quaternion(Vector((1.0, 0.0, 0.0)).rotation_difference(Vector(d / length)))

        for digit, radii in (("thumb", THUMB_RADII), *((f, FINGER_RADII) for f in ("index", "middle", "ring", "little"))):
            for name, r in zip(m.digits.get(digit, ()), radii):
                a, b = self._bone(ev, M, name)
                capsule(a, b, r * palm_length)
        # The palm: one capsule per metacarpal, from the wrist (where they gather) to each knuckle.
        for k in knuckles:
            capsule(wrist + 0.45 * (k - palm_end), k, PALM_RADIUS * palm_length)
        fa, fb = self._bone(ev, M, m.forearm)
        capsule(fa + 0.55 * (fb - fa), fb, 0.24 * palm_length)

    def close(self):
        import bpy

        for o in self.hidden:
            o.hide_render = False
        bpy.data.objects.remove(self.skin)
        bpy.data.metaballs.remove(self.data)
        bpy.data.materials.remove(self.material)



def label_tiles(scene, texts, width, height, size=0.5):
    """[(height, width, 4) RGBA, row 0 at the bottom] per text: dark grey on white, centred, at one
    type size for all of them (the largest that fits the longest), rendered by Blender itself (a
    text object far from the scene, its own orthographic camera)."""
    import bpy
    from mathutils import Matrix

    render = scene.render
    saved = (render.resolution_x, render.resolution_y, scene.camera, render.film_transparent, scene.cycles.samples)
    curve = bpy.data.curves.new(".relaxed_hand label", type="FONT")
    curve.align_x, curve.align_y = "CENTER", "CENTER"
    curve.size = size
    label = bpy.data.objects.new(".relaxed_hand label", curve)
    material = bpy.data.materials.new(".relaxed_hand label")
    material.use_nodes = True
    nodes = material.node_tree.nodes
    nodes.clear()
    emission = nodes.new("ShaderNodeEmission")
    emission.inputs["Color"].default_value = (0.08, 0.08, 0.08, 1.0)
    out = nodes.new("ShaderNodeOutputMaterial")
    material.node_tree.links.new(emission.outputs[0], out.inputs[0])
    curve.materials.append(material)
    far = np.array([0.0, 0.0, 1000.0])
    label.location = tuple(far)
    scene.collection.objects.link(label)
    cam_data = bpy.data.cameras.new(".relaxed_hand label")
    cam_data.type = "ORTHO"
    cam = bpy.data.objects.new(".relaxed_hand label", cam_data)
    cam.matrix_world = Matrix.Translation(tuple(far + np.array([0.0, 0.0, 5.0])))
    cam_data.clip_start, cam_data.clip_end = 1.0, 10.0
    scene.collection.objects.link(cam)
    tiles = []
    try:
        widest = 0.0
        for text in texts:
            curve.body = text
            bpy.context.view_layer.update()
            widest = max(widest, label.dimensions[0])
        # The orthographic scale spans the image's width: the longest text with a margin, and no
        # type taller than half the strip.
        cam_data.ortho_scale = max(widest * 1.15, size * 2.0 * width / height)
        render.resolution_x, render.resolution_y = width, height
        scene.camera = cam
        render.film_transparent = True
        scene.cycles.samples = 4
        folder = tempfile.mkdtemp(prefix="relaxed_hand_label_")
        for n, text in enumerate(texts):
            curve.body = text
            px = _render(scene, os.path.join(folder, f"{n}.png"))
            alpha = px[..., 3:4]
            tiles.append(np.concatenate([px[..., :3] * alpha + (1.0 - alpha), np.ones_like(alpha)], axis=2))
    finally:
        (render.resolution_x, render.resolution_y, scene.camera, render.film_transparent, scene.cycles.samples) = saved
        for thing in (label, cam):
            bpy.data.objects.remove(thing)
        bpy.data.curves.remove(curve)
        bpy.data.cameras.remove(cam_data)
        bpy.data.materials.remove(material)
    return tiles
