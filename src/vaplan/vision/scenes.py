"""Synthetic bin-picking scenes rendered with MuJoCo on the CPU (test data for Ch. 4 perception).

A scene is a table top with ``N`` objects of distinct colours and shapes, seen by a downward-looking
camera (the wrist camera of Fig. 4.15 in its imaging pose). :func:`generate_scene` builds it, either
*uncluttered* (objects on a jittered grid, separated) or *cluttered* (objects dropped into a small
area and let settle with MuJoCo physics, so they touch, lean on and occlude each other), and
:func:`render` returns a :class:`Frame`: RGB, depth in metres along the optical axis, per-object
segmentation and the settled object poses, plus ground-truth grasp angles in image coordinates.

Rendering is offscreen. ``MUJOCO_GL`` defaults to ``egl`` (Mesa's software EGL, Debian packages
``libegl1 libegl-mesa0 libgl1-mesa-dri``); set ``MUJOCO_GL=osmesa`` before the first import to use
OSMesa (``libosmesa6``) instead.

Example
-------
>>> from vaplan.vision.scenes import generate_scene, render
>>> scene = generate_scene(4, cluttered=False, seed=1)
>>> frame = render(scene)                      # doctest: +SKIP
>>> frame.rgb.shape, frame.depth.dtype          # doctest: +SKIP
((480, 640, 3), dtype('float32'))
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

# MuJoCo picks its GL backend when it is first imported: set it before that (no display here).
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from vaplan.errors import InputError, require  # noqa: E402

__all__ = [
    "SceneObject",
    "Scene",
    "Frame",
    "PALETTE",
    "SHAPES",
    "generate_scene",
    "render",
    "scene_xml",
    "add_sensor_noise",
]

#: Distinct, saturated colours (RGB in [0, 1]) given to the objects in order.
PALETTE: tuple[tuple[float, float, float], ...] = (
    (0.85, 0.10, 0.10),
    (0.10, 0.55, 0.15),
    (0.10, 0.25, 0.85),
    (0.95, 0.75, 0.05),
    (0.60, 0.10, 0.70),
    (0.05, 0.70, 0.75),
    (0.95, 0.45, 0.05),
    (0.45, 0.25, 0.10),
    (0.90, 0.40, 0.60),
    (0.20, 0.20, 0.20),
)

#: Shapes cycled through: a long box, a short box, a lying capsule, an upright cylinder.
SHAPES: tuple[str, ...] = ("box", "capsule", "cylinder", "block")

_TABLE_RGBA = (0.78, 0.76, 0.72, 1.0)


@dataclass(frozen=True)
class SceneObject:
    """One object of a scene.

    ``kind`` is the MuJoCo geom type (``box``, ``capsule``, ``cylinder``); ``size`` the MuJoCo size
    vector (half extents for a box; radius and half length for capsule/cylinder). ``pos`` (metres,
    world frame, table top at z = 0) and ``quat`` (w, x, y, z) are the pose; after :func:`render`
    the settled pose is in :attr:`Frame.poses`.
    """

    name: str
    kind: str
    size: tuple[float, ...]
    pos: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    rgb: tuple[float, float, float]


@dataclass(frozen=True)
class Scene:
    """A table with objects and a downward-looking camera ``camera_height`` metres above it."""

    objects: tuple[SceneObject, ...]
    cluttered: bool
    camera_height: float = 0.60
    fovy_deg: float = 58.0
    seed: int | None = None


@dataclass(frozen=True)
class Frame:
    """A rendered RGB-D frame with simulator ground truth.

    Attributes
    ----------
    rgb : (H, W, 3) uint8
    depth : (H, W) float32, metres along the optical axis.
    segmentation : (H, W) int32, index into ``scene.objects`` of the visible object, -1 for table.
    poses : per object, (position (3,), rotation matrix (3, 3)) after settling.
    grasp_angles : per object, the ground-truth grasp angle (radians, image coordinates, along the
        short horizontal side, wrapped to (-pi/2, pi/2]) or ``None`` when the top view is round
        (horizontal extents within 20 % of each other).
    centroids_px : per object, the image position (x = column, y = row) of its centre.
    fx, fy, cx, cy : pinhole intrinsics in pixels (for ground truth only; the perception code
        does not use them).
    """

    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray
    scene: Scene
    poses: tuple[tuple[np.ndarray, np.ndarray], ...]
    grasp_angles: tuple[float | None, ...]
    centroids_px: tuple[tuple[float, float], ...]
    fx: float
    fy: float
    cx: float
    cy: float
    object_masks: tuple[np.ndarray, ...] = field(default=(), repr=False)

    @property
    def plane_distance(self) -> float:
        """Ground-truth camera-to-table distance in metres."""
        return self.scene.camera_height


def _wrap_half_pi(a: float) -> float:
    a = (a + math.pi / 2) % math.pi - math.pi / 2
    return math.pi / 2 if a <= -math.pi / 2 + 1e-12 else a


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))


def _lying_quat(yaw: float) -> tuple[float, float, float, float]:
    # rotate 90 deg about y (axis -> world x), then yaw about z
    qy = np.array([math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0])
    qz = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    w1, x1, y1, z1 = qz
    w2, x2, y2, z2 = qy
    q = (
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
    )
    return tuple(float(v) for v in q)  # type: ignore[return-value]


def _make_object(i: int, shape: str, rng: np.random.Generator, xy, yaw: float, z0: float):
    rgb = PALETTE[i % len(PALETTE)]
    if shape == "box":  # long box
        size = (rng.uniform(0.045, 0.065), rng.uniform(0.018, 0.026), rng.uniform(0.015, 0.03))
        quat, hz = _yaw_quat(yaw), size[2]
        kind = "box"
    elif shape == "block":  # short, squat box (aspect ~1.5)
        size = (rng.uniform(0.03, 0.04), rng.uniform(0.02, 0.025), rng.uniform(0.02, 0.035))
        quat, hz = _yaw_quat(yaw), size[2]
        kind = "box"
    elif shape == "capsule":  # lying capsule
        size = (rng.uniform(0.014, 0.02), rng.uniform(0.03, 0.045))
        quat, hz = _lying_quat(yaw), size[0]
        kind = "capsule"
    elif shape == "cylinder":  # upright cylinder: round top view
        size = (rng.uniform(0.02, 0.03), rng.uniform(0.02, 0.04))
        quat, hz = _yaw_quat(yaw), size[1]
        kind = "cylinder"
    else:
        raise InputError(f"unknown shape {shape!r}; expected one of {SHAPES}", place="shapes")
    pos = (float(xy[0]), float(xy[1]), float(hz + z0))
    return SceneObject(f"obj{i}", kind, tuple(float(s) for s in size), pos, quat, rgb)


def generate_scene(
    n_objects: int,
    *,
    cluttered: bool = False,
    seed: int | None = None,
    shapes: tuple[str, ...] = SHAPES,
    camera_height: float = 0.60,
    spread: float = 0.16,
) -> Scene:
    """Make a random scene of ``n_objects`` objects with distinct colours and cycling shapes.

    Parameters
    ----------
    n_objects : int
        1 to ``len(PALETTE)`` objects.
    cluttered : bool
        False: objects on a jittered grid, at least ~4 cm apart, resting on the table.
        True: objects dropped, overlapping, into a ~10 cm square at staggered heights; MuJoCo
        physics settles them in :func:`render`, so they touch and partly occlude each other.
    seed : int, optional
        Random seed (poses, sizes, yaw).
    shapes : tuple of str
        Shapes cycled through (see :data:`SHAPES`).
    camera_height : float
        Camera height above the table, metres.
    spread : float
        Half-width (metres) of the uncluttered placement area.
    """
    if not 1 <= n_objects <= len(PALETTE):
        raise InputError(f"n_objects must be in [1, {len(PALETTE)}], got {n_objects}", place="n_objects")
    rng = np.random.default_rng(seed)
    objs = []
    if not cluttered:
        cols = math.ceil(math.sqrt(n_objects))
        rows = math.ceil(n_objects / cols)
        cell_x = 2 * spread / cols
        cell_y = 2 * spread * 0.75 / rows
        cells = rng.permutation(rows * cols)[:n_objects]
        for i, c in enumerate(cells):
            r, k = divmod(int(c), cols)
            x = -spread + (k + 0.5) * cell_x + rng.uniform(-0.15, 0.15) * cell_x
            y = -0.75 * spread + (r + 0.5) * cell_y + rng.uniform(-0.15, 0.15) * cell_y
            objs.append(
                _make_object(i, shapes[i % len(shapes)], rng, (x, y), rng.uniform(-math.pi, math.pi), 0.0)
            )
    else:
        for i in range(n_objects):
            x, y = rng.uniform(-0.06, 0.06, size=2)
            objs.append(
                _make_object(
                    i, shapes[i % len(shapes)], rng, (x, y), rng.uniform(-math.pi, math.pi), 0.045 * i
                )
            )
    return Scene(tuple(objs), cluttered, camera_height=camera_height, seed=seed)


def scene_xml(scene: Scene) -> str:
    """The MJCF model of ``scene`` (table, lights, camera ``top``, one free body per object)."""
    h = scene.camera_height
    bodies = []
    for o in scene.objects:
        size = " ".join(f"{s:.5f}" for s in o.size)
        pos = " ".join(f"{p:.5f}" for p in o.pos)
        quat = " ".join(f"{q:.6f}" for q in o.quat)
        rgba = " ".join(f"{c:.3f}" for c in o.rgb) + " 1"
        joint = '<freejoint/>' if scene.cluttered else ""
        bodies.append(
            f'<body name="{o.name}" pos="{pos}" quat="{quat}">{joint}'
            f'<geom name="{o.name}" type="{o.kind}" size="{size}" rgba="{rgba}" '
            f'mass="0.1" friction="1.0 0.01 0.001" material="plastic"/></body>'
        )
    return f"""<mujoco model="binpick">
  <option timestep="0.002" gravity="0 0 -9.81"/>
  <visual><global offwidth="1280" offheight="960"/><quality shadowsize="2048"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.4 0.4 0.4" specular="0 0 0"/></visual>
  <asset><material name="plastic" specular="0.2" shininess="0.3"/></asset>
  <worldbody>
    <light pos="0.15 -0.1 1.2" dir="-0.1 0.1 -1" diffuse="0.5 0.5 0.5" castshadow="true"/>
    <geom name="table" type="plane" size="1 1 0.05" rgba="{' '.join(map(str, _TABLE_RGBA))}"/>
    <camera name="top" pos="0 0 {h:.4f}" xyaxes="1 0 0 0 1 0" fovy="{scene.fovy_deg}"/>
    {''.join(bodies)}
  </worldbody>
</mujoco>"""


def _extents(o: SceneObject) -> np.ndarray:
    """Half extents along the geom's local x, y, z axes."""
    if o.kind == "box":
        return np.array(o.size[:3])
    r, hl = o.size[0], o.size[1]
    if o.kind == "capsule":
        return np.array([r, r, hl + r])
    return np.array([r, r, hl])


def _gt_grasp_angle(o: SceneObject, rot: np.ndarray) -> float | None:
    ext = _extents(o)
    axes = rot.T  # rows: local axes in world coordinates
    up = int(np.argmax(np.abs(axes[:, 2])))
    if abs(axes[up, 2]) < 0.9:  # tilted: leaning on something, no clean top view
        return None
    horiz = [k for k in range(3) if k != up]
    a, b = horiz
    if max(ext[a], ext[b]) < 1.2 * min(ext[a], ext[b]):
        return None
    short = a if ext[a] < ext[b] else b
    d = axes[short]
    # image x = world x, image y (down) = -world y (camera xyaxes "1 0 0 0 1 0", image rows top-down)
    return _wrap_half_pi(math.atan2(-d[1], d[0]))


def render(
    scene: Scene,
    *,
    width: int = 640,
    height: int = 480,
    settle_steps: int = 600,
) -> Frame:
    """Render ``scene`` offscreen; cluttered scenes are first settled for ``settle_steps`` steps.

    Returns
    -------
    Frame
        RGB, depth (metres along the optical axis), segmentation (-1 = table) and ground truth.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    mujoco = require("mujoco", "sim")
    model = mujoco.MjModel.from_xml_string(scene_xml(scene))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    if scene.cluttered:
        for _ in range(settle_steps):
            mujoco.mj_step(model, data)
        data.qvel[:] = 0
        mujoco.mj_forward(model, data)
    renderer = mujoco.Renderer(model, height, width)
    try:
        renderer.update_scene(data, camera="top")
        rgb = renderer.render().copy()
        renderer.enable_depth_rendering()
        renderer.update_scene(data, camera="top")
        depth = renderer.render().astype(np.float32).copy()
        renderer.disable_depth_rendering()
        renderer.enable_segmentation_rendering()
        renderer.update_scene(data, camera="top")
        seg_raw = renderer.render().copy()
        renderer.disable_segmentation_rendering()
    finally:
        renderer.close()
    geom_ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, o.name) for o in scene.objects]
    seg = np.full((height, width), -1, np.int32)
    is_geom = seg_raw[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM)
    for i, gid in enumerate(geom_ids):
        seg[is_geom & (seg_raw[..., 0] == gid)] = i
    f = 0.5 * height / math.tan(math.radians(scene.fovy_deg) / 2)
    cx, cy = (width - 1) / 2, (height - 1) / 2
    poses, angles, cents = [], [], []
    for o, gid in zip(scene.objects, geom_ids, strict=True):
        pos = data.geom_xpos[gid].copy()
        rot = data.geom_xmat[gid].reshape(3, 3).copy()
        poses.append((pos, rot))
        angles.append(_gt_grasp_angle(o, rot))
        zc = scene.camera_height - pos[2]
        cents.append((float(cx + f * pos[0] / zc), float(cy - f * pos[1] / zc)))
    masks = tuple(seg == i for i in range(len(scene.objects)))
    return Frame(
        rgb=rgb,
        depth=depth,
        segmentation=seg,
        scene=scene,
        poses=tuple(poses),
        grasp_angles=tuple(angles),
        centroids_px=tuple(cents),
        fx=f,
        fy=f,
        cx=cx,
        cy=cy,
        object_masks=masks,
    )


def add_sensor_noise(
    frame: Frame,
    *,
    depth_std: float = 0.0015,
    rgb_std: float = 2.0,
    dropout: float = 0.002,
    seed: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """RGB-D camera noise: Gaussian depth noise (metres), RGB noise (grey levels), and
    ``dropout`` fraction of depth pixels set to 0 (no reading), as a RealSense reports."""
    rng = np.random.default_rng(seed)
    depth = frame.depth + rng.normal(0.0, depth_std, frame.depth.shape).astype(np.float32)
    depth[rng.random(depth.shape) < dropout] = 0.0
    rgb = np.clip(frame.rgb.astype(np.float32) + rng.normal(0.0, rgb_std, frame.rgb.shape), 0, 255)
    return rgb.astype(np.uint8), depth.astype(np.float32)
