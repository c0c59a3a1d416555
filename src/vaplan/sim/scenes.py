"""Synthetic bin-picking scenes rendered with MuJoCo on the CPU (test data for Ch. 4 perception).

A scene is a table top with ``N`` objects of distinct colours and mixed shapes, seen by a
downward-looking camera (the wrist camera of Fig. 4.15 in its imaging pose). :func:`generate_scene`
builds it, either *uncluttered* (objects on a jittered grid, separated) or *cluttered* (objects
dropped into a small area and let settle with MuJoCo physics, so they touch, lean on and occlude
each other), and :func:`render` returns a :class:`Frame`: RGB, depth in metres along the optical
axis, per-object segmentation and the settled object poses, plus ground-truth grasp angles in image
coordinates and the camera's true distance to the table and tilt.

What makes the frames realistic (the perception benchmark's conditions):

- a *textured* (procedural wood-like grain and blotches) or *plain* table;
- an off-axis light casting shadows, plus a weak headlight;
- a camera 0.4-0.7 m above the table, tilted by up to a few degrees;
- objects 1-6 cm tall (long boxes, short blocks, lying capsules, upright cylinders), dark ones
  included;
- :func:`add_sensor_noise`: RealSense-like depth artefacts -- a given fraction (1-8 %) of invalid
  pixels (0, NaN, +/-inf or negative) in clusters at depth edges and on dark objects, a few
  scattered ones, depth noise growing with the square of the distance -- and RGB noise.

Rendering is offscreen (``MUJOCO_GL``, set by :mod:`vaplan.sim`: ``egl`` by default, Mesa's software
EGL, Debian packages ``libegl1 libegl-mesa0 libgl1-mesa-dri``; ``osmesa`` with ``libosmesa6``).

Example
-------
>>> from vaplan.sim.scenes import generate_scene, render
>>> scene = generate_scene(4, cluttered=False, seed=1)
>>> frame = render(scene)                      # doctest: +SKIP
>>> frame.rgb.shape, frame.depth.dtype          # doctest: +SKIP
((480, 640, 3), dtype('float32'))
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from vaplan._checks import check_int, check_number
from vaplan.errors import InputError, require

__all__ = [
    "SceneObject",
    "Scene",
    "Frame",
    "PALETTE",
    "SHAPES",
    "TABLES",
    "ARTEFACT_LEVELS",
    "generate_scene",
    "render",
    "scene_xml",
    "add_sensor_noise",
    "object_extents",
    "short_axis",
]

#: Distinct, saturated colours (RGB in [0, 1]) given to the objects in order (the last two dark).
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

#: Table surfaces.
TABLES: tuple[str, ...] = ("plain", "textured")

#: Named depth-artefact levels of :func:`add_sensor_noise`: fraction of invalid depth pixels.
ARTEFACT_LEVELS: dict[str, float] = {"low": 0.01, "medium": 0.04, "high": 0.08}

_TABLE_RGBA = (0.78, 0.76, 0.72, 1.0)
#: Albedo (mean RGB) under which an object counts as dark (its depth drops out in clusters).
_DARK = 0.35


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
    """A table with objects and a camera ``camera_height`` metres above it.

    ``tilt`` (radians) rotates the camera's optical axis away from straight down, about the
    horizontal axis at angle ``tilt_axis`` (radians from world x); the optical axis still meets the
    table at the origin. ``table`` is one of :data:`TABLES`; ``texture_seed`` draws its grain.
    """

    objects: tuple[SceneObject, ...]
    cluttered: bool
    camera_height: float = 0.60
    fovy_deg: float = 58.0
    seed: int | None = None
    tilt: float = 0.0
    tilt_axis: float = 0.0
    table: str = "plain"
    texture_seed: int = 0

    @property
    def camera_rotation(self) -> np.ndarray:
        """Camera frame axes (columns x, y, z) in world coordinates; the camera looks along -z."""
        a = np.array([math.cos(self.tilt_axis), math.sin(self.tilt_axis), 0.0])
        k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
        return np.eye(3) + math.sin(self.tilt) * k + (1 - math.cos(self.tilt)) * (k @ k)

    @property
    def camera_position(self) -> np.ndarray:
        """Camera centre, placed so that the optical axis meets the table at the origin."""
        d = -self.camera_rotation[:, 2]
        return -(self.camera_height / -d[2]) * d


@dataclass(frozen=True)
class Frame:
    """A rendered RGB-D frame with simulator ground truth.

    Attributes
    ----------
    rgb : (H, W, 3) uint8
    depth : (H, W) float32, metres along the optical axis.
    segmentation : (H, W) int32, index into ``scene.objects`` of the visible object, -1 for table.
    poses : per object, (position (3,), rotation matrix (3, 3)) after settling.
    grasp_angles : per object, the ground-truth grasp angle (radians, image coordinates, the image
        direction of the short horizontal side, wrapped to (-pi/2, pi/2]) or ``None`` when the top
        view is round (horizontal extents within 20 % of each other) or the object is tilted.
    centroids_px : per object, the image position (x = column, y = row) of its centre.
    fx, fy, cx, cy : pinhole intrinsics in pixels (for ground truth only; the perception code
        does not need them).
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
        """Ground truth: distance (metres) from the camera to the table along the optical axis."""
        return self.scene.camera_height / math.cos(self.scene.tilt)

    @property
    def tilt(self) -> float:
        """Ground truth: angle (radians) between the optical axis and the table's normal."""
        return self.scene.tilt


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


def _make_object(i: int, shape: str, rng: np.random.Generator, xy, yaw: float, z0: float, heights):
    """One object; ``heights = (lo, hi)`` draws its height (metres), ``None`` the shape's own
    classic range (the picking cell's objects)."""
    rgb = PALETTE[i % len(PALETTE)]

    def half_height(lo, hi):
        v = rng.uniform(lo, hi)
        return v if heights is None else 0.5 * rng.uniform(*heights)

    if shape == "box":  # long box
        size = (rng.uniform(0.045, 0.065), rng.uniform(0.018, 0.026), half_height(0.015, 0.03))
        quat, hz = _yaw_quat(yaw), size[2]
        kind = "box"
    elif shape == "block":  # short, squat box (aspect ~1.5)
        size = (rng.uniform(0.03, 0.04), rng.uniform(0.02, 0.025), half_height(0.02, 0.035))
        quat, hz = _yaw_quat(yaw), size[2]
        kind = "box"
    elif shape == "capsule":  # lying capsule: its diameter is its height
        r = rng.uniform(0.014, 0.02)
        if heights is not None:
            r = 0.5 * rng.uniform(max(heights[0], 0.016), min(heights[1], 0.04))
        size = (r, rng.uniform(0.03, 0.045))
        quat, hz = _lying_quat(yaw), size[0]
        kind = "capsule"
    elif shape == "cylinder":  # upright cylinder: round top view
        size = (rng.uniform(0.02, 0.03), half_height(0.02, 0.04))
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
    camera_height: float | None = 0.60,
    tilt_deg: float | None = 0.0,
    table: str | None = "plain",
    heights: tuple[float, float] | None = (0.01, 0.06),
    spread: float = 0.16,
) -> Scene:
    """Make a random scene of ``n_objects`` objects with distinct colours and cycling shapes.

    Parameters
    ----------
    n_objects : int
        1 to ``len(PALETTE)`` objects.
    cluttered : bool
        False: objects on a jittered grid, at least ~4 cm apart, resting on the table.
        True: objects dropped, overlapping, into a ~12 cm square at staggered heights; MuJoCo
        physics settles them in :func:`render`, so they touch and partly occlude each other.
    seed : int, optional
        Random seed (poses, sizes, yaw, camera, table).
    shapes : tuple of str
        Shapes cycled through (see :data:`SHAPES`).
    camera_height : float or None
        Camera height above the table, metres; ``None`` draws it from U(0.4, 0.7).
    tilt_deg : float or None
        Camera tilt, degrees; ``None`` draws it from U(0, 5) about a random horizontal axis.
    table : str or None
        One of :data:`TABLES`; ``None`` draws one.
    heights : (lo, hi) or None
        Object heights (metres) drawn from U(lo, hi) (capsules: their diameter, at least 1.6 cm);
        ``None``: each shape's classic size range (2.8-8 cm tall, the picking cell's objects).
    spread : float
        Half-width (metres) of the uncluttered placement area.

    Examples
    --------
    >>> s = generate_scene(5, seed=3, camera_height=None, tilt_deg=None, table=None)
    >>> len(s.objects), 0.4 <= s.camera_height <= 0.7, s.table in TABLES
    (5, True, True)
    """
    n_objects = check_int(n_objects, "", low=1, high=len(PALETTE), place="n_objects")
    if table is not None and table not in TABLES:
        raise InputError(f"unknown table {table!r}; expected one of {TABLES}", place="table")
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
            objs.append(_make_object(i, shapes[i % len(shapes)], rng, (x, y), rng.uniform(-math.pi, math.pi),
                                     0.0, heights))
    else:
        for i in range(n_objects):
            x, y = rng.uniform(-0.06, 0.06, size=2)
            objs.append(_make_object(i, shapes[i % len(shapes)], rng, (x, y), rng.uniform(-math.pi, math.pi),
                                     0.045 * i, heights))
    # the camera and table draw from their own stream: the object layouts do not depend on them
    crng = np.random.default_rng([0 if seed is None else int(seed), 7])
    h = float(crng.uniform(0.4, 0.7)) if camera_height is None else float(camera_height)
    tilt = float(crng.uniform(0.0, 5.0)) if tilt_deg is None else float(tilt_deg)
    axis = float(crng.uniform(-math.pi, math.pi))
    tab = str(crng.choice(TABLES)) if table is None else table
    return Scene(tuple(objs), cluttered, camera_height=h, seed=seed, tilt=math.radians(tilt),
                 tilt_axis=axis if tilt else 0.0, table=tab, texture_seed=int(crng.integers(2**31)))


def _table_texture(seed: int, size: int = 1024) -> bytes:
    """A wood-like table texture (grain stripes, blotches, a few marks) as PNG bytes."""
    cv2 = require("cv2", "vision")
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32) / size
    low = cv2.resize(rng.random((8, 8)).astype(np.float32), (size, size), interpolation=cv2.INTER_CUBIC)
    mid = cv2.resize(rng.random((32, 32)).astype(np.float32), (size, size), interpolation=cv2.INTER_CUBIC)
    warp = 0.6 * low + 0.15 * mid
    grain = 0.5 + 0.5 * np.sin(2 * math.pi * (rng.uniform(40, 70) * (yy + 0.08 * warp)))
    fine = rng.random((size, size)).astype(np.float32)
    fine = cv2.GaussianBlur(fine, (0, 0), 1.0)
    v = 0.55 * grain + 0.25 * low + 0.2 * fine
    base = np.array(rng.choice([(0.62, 0.47, 0.32), (0.72, 0.66, 0.55), (0.55, 0.52, 0.50)]))
    img = base[None, None, :] * (0.72 + 0.45 * v[..., None])
    for _ in range(int(rng.integers(2, 6))):  # marks: small darker blotches
        cx, cy, r = rng.integers(0, size), rng.integers(0, size), int(rng.integers(4, 14))
        cv2.circle(img, (int(cx), int(cy)), r, tuple(float(c) for c in base * 0.55), -1, lineType=cv2.LINE_AA)
    u8 = np.clip(img * 255, 0, 255).astype(np.uint8)
    ok, png = cv2.imencode(".png", u8[:, :, ::-1])
    return png.tobytes()


def scene_xml(scene: Scene) -> str:
    """The MJCF model of ``scene`` (table, lights, camera ``top``, one free body per object).

    A textured table refers to the asset ``table.png`` (:func:`render` passes it)."""
    rot = scene.camera_rotation
    pos = " ".join(f"{p:.5f}" for p in scene.camera_position)
    xy = " ".join(f"{v:.6f}" for v in (*rot[:, 0], *rot[:, 1]))
    bodies = []
    for o in scene.objects:
        size = " ".join(f"{s:.5f}" for s in o.size)
        opos = " ".join(f"{p:.5f}" for p in o.pos)
        quat = " ".join(f"{q:.6f}" for q in o.quat)
        rgba = " ".join(f"{c:.3f}" for c in o.rgb) + " 1"
        joint = '<freejoint/>' if scene.cluttered else ""
        bodies.append(
            f'<body name="{o.name}" pos="{opos}" quat="{quat}">{joint}'
            f'<geom name="{o.name}" type="{o.kind}" size="{size}" rgba="{rgba}" '
            f'mass="0.1" friction="1.0 0.01 0.001" material="plastic"/></body>'
        )
    if scene.table == "textured":
        tex = ('<texture name="wood" type="2d" file="table.png"/>'
               '<material name="table" texture="wood" texrepeat="1 1" specular="0.05"/>')
        table = '<geom name="table" type="plane" size="0.8 0.8 0.05" material="table"/>'
    else:
        tex = ""
        table = f'<geom name="table" type="plane" size="1 1 0.05" rgba="{" ".join(map(str, _TABLE_RGBA))}"/>'
    return f"""<mujoco model="binpick">
  <option timestep="0.002" gravity="0 0 -9.81"/>
  <visual><global offwidth="1280" offheight="960"/><quality shadowsize="4096"/>
    <headlight ambient="0.30 0.30 0.30" diffuse="0.25 0.25 0.25" specular="0 0 0"/></visual>
  <asset><material name="plastic" specular="0.2" shininess="0.3"/>{tex}</asset>
  <worldbody>
    <light pos="0.5 -0.4 0.9" dir="-0.5 0.4 -0.9" diffuse="0.6 0.6 0.6" castshadow="true" directional="true"/>
    {table}
    <camera name="top" pos="{pos}" xyaxes="{xy}" fovy="{scene.fovy_deg}"/>
    {''.join(bodies)}
  </worldbody>
</mujoco>"""


def object_extents(o: SceneObject) -> np.ndarray:
    """Half extents (metres) of an object along its geom's local x, y, z axes."""
    if o.kind == "box":
        return np.array(o.size[:3])
    r, hl = o.size[0], o.size[1]
    if o.kind == "capsule":
        return np.array([r, r, hl + r])
    return np.array([r, r, hl])


def short_axis(o: SceneObject, rot: np.ndarray) -> np.ndarray | None:
    """World unit vector of an object's short horizontal side (the fingers' closing direction).

    ``rot`` is the geom's rotation matrix (columns: local axes in world coordinates). ``None``
    when the object is tilted (leaning: no clean top view) or its top view is round (horizontal
    extents within 20 % of each other).
    """
    ext = object_extents(o)
    axes = np.asarray(rot).T  # rows: local axes in world coordinates
    up = int(np.argmax(np.abs(axes[:, 2])))
    if abs(axes[up, 2]) < 0.9:
        return None
    a, b = [k for k in range(3) if k != up]
    if max(ext[a], ext[b]) < 1.2 * min(ext[a], ext[b]):
        return None
    return axes[a if ext[a] < ext[b] else b].copy()


def _project(scene: Scene, f: float, cx: float, cy: float, p: np.ndarray) -> tuple[float, float, float]:
    """Pinhole projection (col, row, depth) of a world point into the scene's camera."""
    xc = scene.camera_rotation.T @ (np.asarray(p, float) - scene.camera_position)
    z = -xc[2]
    return cx + f * xc[0] / z, cy - f * xc[1] / z, z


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
    mujoco = require("mujoco", "sim")
    assets = {"table.png": _table_texture(scene.texture_seed)} if scene.table == "textured" else {}
    model = mujoco.MjModel.from_xml_string(scene_xml(scene), assets)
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
        u, v, _ = _project(scene, f, cx, cy, pos)
        cents.append((float(u), float(v)))
        s = short_axis(o, rot)
        if s is None:
            angles.append(None)
        else:
            top = pos + np.array([0.0, 0.0, float(np.abs(rot[2, :]) @ object_extents(o))])
            u0, v0, _ = _project(scene, f, cx, cy, top - 0.01 * s)
            u1, v1, _ = _project(scene, f, cx, cy, top + 0.01 * s)
            angles.append(_wrap_half_pi(math.atan2(v1 - v0, u1 - u0)))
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


_BAD_VALUES = np.array([0.0, np.nan, np.inf, -np.inf, -1.0], np.float32)


def _blobs(rng: np.random.Generator, shape, seeds: np.ndarray, radius: tuple[int, int]) -> np.ndarray:
    """Union of irregular blobs (jittered discs of random radius) centred on ``seeds`` (row, col)."""
    cv2 = require("cv2", "vision")
    out = np.zeros(shape, np.uint8)
    for r, c in seeds:
        rad = int(rng.integers(radius[0], radius[1] + 1))
        for _ in range(3):
            dr, dc = rng.integers(-rad, rad + 1, size=2)
            cv2.circle(out, (int(c + dc // 2), int(r + dr // 2)), max(1, rad // 2 + int(rng.integers(0, rad // 2 + 1))),
                       1, -1)
    return out > 0


def add_sensor_noise(
    frame: Frame,
    *,
    invalid: float | str = 0.002,
    depth_std: float = 0.0015,
    rgb_std: float = 2.0,
    seed: int | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """RealSense-like camera artefacts on a rendered frame: ``(rgb, depth)``.

    - depth noise ``N(0, depth_std (z / 0.5 m)^2)`` (metres; structured-light / stereo error
      grows with the square of the distance);
    - a fraction ``invalid`` of the depth pixels without a reading: up to half in clusters in a
      band of about 3 px (at 640 x 480) along depth edges (occlusion shadows), up to a quarter in
      clusters on dark objects (low return), the rest
      spread over the image (half clustered, half single pixels); each invalid pixel is one of 0, NaN, +inf, -inf or a negative value, as drivers
      and file formats report a missing reading;
    - RGB noise ``N(0, rgb_std)`` grey levels.

    Parameters
    ----------
    invalid : float or str
        Fraction in [0, 0.5], or a name of :data:`ARTEFACT_LEVELS` (``low`` 1 %, ``medium`` 4 %,
        ``high`` 8 %).
    """
    cv2 = require("cv2", "vision")
    if isinstance(invalid, str):
        if invalid not in ARTEFACT_LEVELS:
            raise InputError(f"unknown artefact level {invalid!r}; choose from {', '.join(ARTEFACT_LEVELS)}",
                             place="invalid")
        invalid = ARTEFACT_LEVELS[invalid]
    invalid = check_number(invalid, "", low=0, high=0.5, place="invalid")
    rng = np.random.default_rng(seed)
    d0 = frame.depth
    h, w = d0.shape
    n_px = h * w
    depth = d0 + (depth_std * (d0 / 0.5) ** 2 * rng.standard_normal(d0.shape)).astype(np.float32)
    bad = np.zeros((h, w), bool)
    target = float(invalid) * n_px
    scale = max(1, round(min(h, w) / 160))
    if target > 0:
        gx = cv2.Sobel(d0, cv2.CV_32F, 1, 0, ksize=3)
        gy = cv2.Sobel(d0, cv2.CV_32F, 0, 1, ksize=3)
        edge = np.hypot(gx, gy) > 0.004
        dark = np.zeros((h, w), bool)
        for o, m in zip(frame.scene.objects, frame.object_masks, strict=False):
            if float(np.mean(o.rgb)) < _DARK:
                dark |= m
        near_edge = cv2.dilate(edge.astype(np.uint8), np.ones((2 * scale + 1, 2 * scale + 1), np.uint8)) > 0
        for where, allowed, share in ((edge, near_edge, 0.5), (dark, dark, 0.25)):
            idx = np.flatnonzero(where)
            want = min(share * target, 0.6 * allowed.sum())
            for _ in range(20):  # a few rounds of blobs until this source has its share
                if not idx.size or (bad & allowed).sum() >= 0.8 * want or bad.sum() >= target:
                    break
                k = rng.choice(idx, size=max(1, int(want / (60 * scale * scale))))
                bad |= _blobs(rng, (h, w), np.c_[k // w, k % w], (scale, 2 * scale)) & allowed
        # the rest: half in clusters anywhere (glare, low-texture patches), half scattered
        free = np.flatnonzero(~bad)
        goal = bad.sum() + 0.5 * max(0.0, target - bad.sum())
        for _ in range(20):
            if bad.sum() >= goal or not free.size:
                break
            k = rng.choice(free, size=max(1, int((goal - bad.sum()) / (40 * scale * scale))))
            bad |= _blobs(rng, (h, w), np.c_[k // w, k % w], (scale, 2 * scale))
        rest = int(max(0.0, target - bad.sum()))
        if rest:
            free = np.flatnonzero(~bad)
            bad.ravel()[rng.choice(free, size=min(rest, free.size), replace=False)] = True
    depth[bad] = rng.choice(_BAD_VALUES, size=int(bad.sum()))
    rgb = np.clip(frame.rgb.astype(np.float32) + rng.normal(0.0, rgb_std, frame.rgb.shape), 0, 255)
    return rgb.astype(np.uint8), depth.astype(np.float32)
