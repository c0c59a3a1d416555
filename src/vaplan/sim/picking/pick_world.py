"""The MuJoCo picking cell of thesis Ch. 6: table, 4-DoF Cartesian arm, gripper, wrist RGB-D camera.

Model (section 4.1.16, Fig. 4.15): a Cartesian gantry with slide joints X, Y, Z and a hinge for the
roll about the vertical axis, each driven by a stiff position servo that integrates the commanded
velocity (a velocity-controlled arm, as Eq. 4.14 commands it); a two-finger parallel gripper
(two slide joints, position servos) whose fingers close along the image x axis; and a wrist camera
at the palm looking straight down, co-linear with the gripper axis, so the camera-to-gripper
transform is a constant in-image offset (zero here). The robot's own geoms are in geom groups 3
(gantry, palm) and 4 (fingers); the robot's perception renders neither, the operator's HUD image
shows the fingers (:meth:`Cell.frame` ``gripper=True``).

Objects: four *targets* (distinct colours and shapes, :mod:`vaplan.sim.scenes`) and *clutter*
objects (other colours). ``uncluttered``: all on a jittered grid, separated; ``cluttered``: dropped
into a small area and settled by physics, touching and occluding each other. All are free bodies.

Cheap physics: ``timestep = 0.01`` s (implicit-fast integrator), control at 20 Hz
(:data:`CONTROL_DT`), the camera rendered only when a module asks for a frame, at 320x240.
"""

from __future__ import annotations

import math
import os
import threading
from dataclasses import dataclass, replace

import numpy as np

from vaplan._checks import check_int
from vaplan.errors import InputError, require
from vaplan.sim.scenes import PALETTE, Scene, SceneObject, generate_scene

__all__ = [
    "CONDITIONS",
    "CONTROL_DT",
    "TIMESTEP",
    "IMAGING_HEIGHT",
    "FINGER_LENGTH",
    "CellScene",
    "Realism",
    "REALISM",
    "CLEAN",
    "extrinsic_error",
    "CameraFrame",
    "Cell",
    "generate_cell_scene",
    "cell_xml",
]

CONDITIONS = ("uncluttered", "cluttered")
#: Physics step, seconds.
TIMESTEP = 0.01
#: Control period (commands are held this long), seconds.
CONTROL_DT = 0.05
#: Camera (palm) height above the table in the imaging pose, metres (Fig. 6.1).
IMAGING_HEIGHT = 0.55
#: Palm to fingertip, metres.
FINGER_LENGTH = 0.24
#: Finger opening limits (each finger's offset from the axis), metres.
FINGER_OPEN = 0.06
FINGER_CLOSED = 0.0
#: Camera resolution (columns, rows) and vertical field of view.
WIDTH, HEIGHT, FOVY = 320, 240, 58.0
N_TARGETS = 4

_ROBOT_GROUP = 3
#: Clear (transparent) objects' geom group: in the colour image, not in the depth image.
_CLEAR_GROUP = 5
#: The fingers' geom group: hidden from the robot's perception (which knows its own gripper), shown
#: in the operator's HUD image (:meth:`Cell.frame` with ``gripper=True``).
_FINGER_GROUP = 4


@dataclass(frozen=True)
class Realism:
    """What makes the cell as hard as a real one: the world's and the sensors' sources of failure.

    Every value is a physical property of the scene, the robot or the camera; none sets a failure
    rate. docs/picking_cell.md ("Sources of failure") gives each one's measured effect.

    Attributes
    ----------
    extrinsic_mm : float
        Standard deviation (mm, per horizontal axis) of the camera's offset from the gripper axis,
        one draw per robot (per experiment seed): the robot's perception assumes the co-linear
        mounting of Fig. 4.15, the camera is not quite there.
    extrinsic_deg : float
        Standard deviation (degrees) of the camera's yaw about the gripper axis, one draw per robot.
    bin_specular : float
        Specular reflectance of the bin floor (MuJoCo material ``specular``; shininess 1): the
        wrist's ring light shows as a highlight under the camera.
    ring_light : float
        Specular intensity of the light at the camera (MuJoCo's headlight).
    dark_share, transparent_share : float
        Chance that a clutter object is dark (albedo x 0.15) or clear plastic (alpha 0.3, invisible to
        the depth camera: an active-IR depth sensor reads the surface behind it).
    friction : tuple of float
        Range of the items' sliding friction coefficient (uniform; smooth plastic to rubber).
    mass : tuple of float
        Range of the items' mass, kg (uniform); a heavy, slippery item slides out of the grasp.
    stack_share : float
        Cluttered: chance that an object is dropped onto one dropped before it (stacked; one on
        each, never a tower).
    mixed_clutter : bool
        The clutter's colours are a random draw from the clutter palette (orange, pink and brown,
        look-alikes of the yellow and red items, among them); ``False``: always the first ones.
    """

    extrinsic_mm: float = 4.0
    extrinsic_deg: float = 1.0
    bin_specular: float = 0.5
    ring_light: float = 0.4
    dark_share: float = 0.25
    transparent_share: float = 0.4
    friction: tuple[float, float] = (0.35, 1.2)
    mass: tuple[float, float] = (0.05, 0.25)
    stack_share: float = 0.15
    mixed_clutter: bool = True


#: The default world (docs/picking_cell.md, "Sources of failure").
REALISM = Realism()
#: A cell without the added sources of failure (the co-linear camera, a matt bin, no ring light,
#: no dark or clear clutter, rubbery light items, nothing stacked): the world before them.
CLEAN = Realism(extrinsic_mm=0.0, extrinsic_deg=0.0, bin_specular=0.0, ring_light=0.0, dark_share=0.0,
                transparent_share=0.0, friction=(1.2, 1.2), mass=(0.08, 0.08), stack_share=0.0,
                mixed_clutter=False)


def extrinsic_error(seed: int, realism: Realism = REALISM) -> tuple[float, float, float]:
    """One robot's camera-to-gripper error ``(dx, dy, dyaw)`` (metres, radians; in the wrist frame),
    drawn from ``seed`` (the experiment's: the same robot in every trial)."""
    rng = np.random.default_rng([int(seed) % 2**32, 31])
    dx, dy = rng.normal(0.0, realism.extrinsic_mm / 1000.0, 2)
    return float(dx), float(dy), float(rng.normal(0.0, math.radians(realism.extrinsic_deg)))


@dataclass(frozen=True)
class CellScene:
    """A cell layout: ``objects[:n_targets]`` are the targets, the rest clutter.

    ``alpha``, ``friction`` and ``mass`` are per object (empty: opaque, friction 1.2, 0.08 kg);
    ``bin_specular`` and ``ring_light`` are the layout's lighting (:class:`Realism`)."""

    objects: tuple[SceneObject, ...]
    condition: str
    n_targets: int = N_TARGETS
    seed: int | None = None
    alpha: tuple[float, ...] = ()
    friction: tuple[float, ...] = ()
    mass: tuple[float, ...] = ()
    bin_specular: float = 0.0
    ring_light: float = 0.0

    @property
    def targets(self) -> tuple[SceneObject, ...]:
        return self.objects[: self.n_targets]

    @property
    def clutter(self) -> tuple[SceneObject, ...]:
        return self.objects[self.n_targets:]


def generate_cell_scene(condition: str = "uncluttered", *, seed: int | None = None, n_clutter: int | None = None,
                        realism: Realism = REALISM) -> CellScene:
    """Random layout for ``condition`` (``uncluttered`` | ``cluttered``), reusing
    :func:`vaplan.sim.scenes.generate_scene` (classic object sizes) for shapes, sizes, colours and poses.

    Uncluttered: 4 targets + 2 clutter objects on a jittered grid (+-22 cm), separated.
    Cluttered: 4 targets + 4 clutter objects dropped at staggered heights into a +-12 cm square
    (the vision generator's +-6 cm square scaled by 2), a share of them (``realism.stack_share``)
    onto an object dropped before them, settled by physics when the :class:`Cell` is built.
    ``realism`` also draws the clutter's dark and clear objects and every item's friction and mass
    (from a stream of their own: the layout's shapes and poses do not depend on them).
    """
    if condition not in CONDITIONS:
        raise InputError(f"unknown condition {condition!r}; expected uncluttered or cluttered", place="--condition")
    cluttered = condition == "cluttered"
    k = n_clutter if n_clutter is not None else (4 if cluttered else 2)
    k = check_int(k, "", low=0, high=len(PALETTE) - N_TARGETS, place="n_clutter")
    sc: Scene = generate_scene(N_TARGETS + k, cluttered=cluttered, seed=seed, spread=0.22, heights=None)
    objs = []
    for i, o in enumerate(sc.objects):
        name = f"target{i}" if i < N_TARGETS else f"clutter{i - N_TARGETS}"
        pos = o.pos
        if cluttered:
            pos = (2.0 * pos[0], 2.0 * pos[1], pos[2])
        objs.append(replace(o, name=name, pos=pos))
    mrng = np.random.default_rng([0 if seed is None else int(seed) % 2**32, 17])
    if realism.mixed_clutter and len(objs) > N_TARGETS:
        # the clutter's colours drawn from the clutter palette, look-alikes of the items included
        # (orange beside the yellow and red items, pink beside the red one)
        pick = mrng.permutation(np.arange(N_TARGETS, len(PALETTE)))[: len(objs) - N_TARGETS]
        objs[N_TARGETS:] = [replace(o, rgb=PALETTE[int(k)]) for o, k in zip(objs[N_TARGETS:], pick, strict=True)]
    alpha = []
    stacked: set[int] = set()  # dropped onto another (one on each, never a tower)
    under: set[int] = set()
    for i, o in enumerate(objs):
        u = mrng.random()
        a = 1.0
        if i >= N_TARGETS and u < realism.transparent_share:
            a = 0.3
        elif i >= N_TARGETS and u < realism.transparent_share + realism.dark_share:
            objs[i] = replace(o, rgb=tuple(0.15 * c for c in o.rgb))
        alpha.append(a)
        free = [j for j in range(i) if j not in stacked and j not in under]
        if cluttered and free and mrng.random() < realism.stack_share:
            j = free[int(mrng.integers(0, len(free)))]
            below = objs[j]
            jit = mrng.normal(0.0, 0.01, 2)
            objs[i] = replace(objs[i], pos=(below.pos[0] + jit[0], below.pos[1] + jit[1], objs[i].pos[2]))
            stacked.add(i)
            under.add(j)
    fr = tuple(float(v) for v in mrng.uniform(*realism.friction, len(objs)))
    ms = tuple(float(v) for v in mrng.uniform(*realism.mass, len(objs)))
    return CellScene(tuple(objs), condition, N_TARGETS, seed, tuple(alpha), fr, ms,
                     realism.bin_specular, realism.ring_light)


def cell_xml(scene: CellScene) -> str:
    """MJCF of the cell with ``scene``'s objects (free bodies)."""
    bodies = []
    for o in scene.objects:
        size = " ".join(f"{s:.5f}" for s in o.size)
        pos = " ".join(f"{p:.5f}" for p in o.pos)
        quat = " ".join(f"{q:.6f}" for q in o.quat)
        rgba = " ".join(f"{c:.3f}" for c in o.rgb) + " 1"
        bodies.append(
            f'<body name="{o.name}" pos="{pos}" quat="{quat}"><freejoint/>'
            f'<geom name="{o.name}" type="{o.kind}" size="{size}" rgba="{rgba}" mass="0.08" '
            f'friction="1.2 0.1 0.001" condim="4" material="plastic"/></body>'
        )
    fz = FINGER_LENGTH / 2
    return f"""<mujoco model="picking_cell">
  <compiler angle="radian"/>
  <option timestep="{TIMESTEP}" integrator="implicitfast" cone="elliptic" impratio="10" gravity="0 0 -9.81"/>
  <visual><global offwidth="{WIDTH}" offheight="{HEIGHT}"/><map znear="0.01" zfar="3"/>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.45 0.45 0.45" specular="0 0 0"/></visual>
  <asset><material name="plastic" specular="0.2" shininess="0.3"/>
    <material name="bin" specular="0" shininess="1"/></asset>
  <default><geom solref="0.02 1" solimp="0.9 0.95 0.001"/></default>
  <worldbody>
    <light pos="0.1 -0.1 1.2" dir="-0.1 0.1 -1" diffuse="0.45 0.45 0.45" castshadow="false"/>
    <geom name="table" type="plane" size="1 1 0.05" rgba="0.78 0.76 0.72 1" friction="1 0.01 0.001"
          material="bin"/>
    <body name="carriage" pos="0 0 0" gravcomp="1">
      <joint name="x" type="slide" axis="1 0 0" range="-0.3 0.3" damping="20" armature="1"/>
      <joint name="y" type="slide" axis="0 1 0" range="-0.3 0.3" damping="20" armature="1"/>
      <joint name="z" type="slide" axis="0 0 1" range="0.12 0.6" damping="20" armature="1"/>
      <geom name="gantry" type="box" size="0.01 0.01 0.01" group="{_ROBOT_GROUP}" contype="0" conaffinity="0" mass="2"/>
      <body name="wrist" gravcomp="1">
        <joint name="roll" type="hinge" axis="0 0 1" range="-3.2 3.2" damping="2" armature="0.05"/>
        <geom name="palm" type="box" size="0.06 0.02 0.008" pos="0 0 0.01" group="{_ROBOT_GROUP}" mass="0.3" rgba="0.3 0.3 0.3 1"/>
        <camera name="wrist" pos="0 0 0" xyaxes="1 0 0 0 1 0" fovy="{FOVY}"/>
        <body name="finger_l" pos="0 0 0" gravcomp="1">
          <joint name="fl" type="slide" axis="-1 0 0" range="{FINGER_CLOSED} {FINGER_OPEN}" damping="5"/>
          <geom name="finger_l" type="box" size="0.005 0.012 {fz:.4f}" pos="0 0 {-fz:.4f}" group="{_FINGER_GROUP}"
                mass="0.05" friction="1.5 0.1 0.001" condim="4" rgba="0.2 0.2 0.2 1"/>
        </body>
        <body name="finger_r" pos="0 0 0" gravcomp="1">
          <joint name="fr" type="slide" axis="1 0 0" range="{FINGER_CLOSED} {FINGER_OPEN}" damping="5"/>
          <geom name="finger_r" type="box" size="0.005 0.012 {fz:.4f}" pos="0 0 {-fz:.4f}" group="{_FINGER_GROUP}"
                mass="0.05" friction="1.5 0.1 0.001" condim="4" rgba="0.2 0.2 0.2 1"/>
        </body>
      </body>
    </body>
    {''.join(bodies)}
  </worldbody>
  <actuator>
    <position name="ax" joint="x" kp="4000" kv="200" ctrlrange="-0.3 0.3"/>
    <position name="ay" joint="y" kp="4000" kv="200" ctrlrange="-0.3 0.3"/>
    <position name="az" joint="z" kp="4000" kv="200" ctrlrange="0.12 0.6"/>
    <position name="aroll" joint="roll" kp="200" kv="10" ctrlrange="-3.2 3.2"/>
    <position name="afl" joint="fl" kp="60" kv="2" ctrlrange="-0.03 {FINGER_OPEN}" forcerange="-10 10"/>
    <position name="afr" joint="fr" kp="60" kv="2" ctrlrange="-0.03 {FINGER_OPEN}" forcerange="-10 10"/>
  </actuator>
</mujoco>"""


@dataclass(frozen=True)
class CameraFrame:
    """A wrist-camera frame: RGB (uint8), depth (metres along the optical axis), segmentation
    (object index, -1 for the table; ground truth, used by outcome detection and tests only)."""

    rgb: np.ndarray
    depth: np.ndarray
    segmentation: np.ndarray
    time: float
    focal: float

    @property
    def shape(self) -> tuple[int, int]:
        return self.depth.shape  # type: ignore[return-value]


class Cell:
    """One simulated picking cell (model, data, lazy renderer) with the arm's command interface.

    Command interface (what both the autonomous modules and the simulated/live operators use):
    :meth:`command` sets the arm velocity ``(vx, vy, vz, wz)`` in the *camera frame* (x right,
    y up in the image, z up; roll rate about the vertical) and :meth:`set_gripper`; :meth:`advance`
    runs the physics for a number of control periods. Readings: :meth:`frame` (camera), the arm
    pose (:attr:`pose`, the robot's own odometry), :attr:`time`.
    """

    def __init__(self, scene: CellScene, *, width: int = WIDTH, height: int = HEIGHT, settle: float = 1.0,
                 extrinsic: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
        self.mujoco = require("mujoco", "sim")
        mj = self.mujoco
        self.scene = scene
        self.model, self._shared = _shared_model(scene, width, height)
        self.data = mj.MjData(self.model)
        self.width, self.height = width, height
        m = self.model
        sh = self._shared
        self._qadr = sh["qadr"]
        self._obj_geoms = sh["obj_geoms"]
        self._obj_bodies = sh["obj_bodies"]
        self._geom_to_obj = sh["geom_to_obj"]
        self._table = sh["table"]
        self._fingers = sh["fingers"]
        self._robot = sh["robot"]
        self._opt = sh["opt"]
        self._opt_hud = sh["opt_hud"]
        self.focal = 0.5 * height / math.tan(math.radians(FOVY) / 2)
        self.setpoint = np.array([0.0, 0.0, IMAGING_HEIGHT, 0.0])
        self.gripper = FINGER_OPEN
        self.velocity = np.zeros(4)
        self.frames_rendered = 0
        self.steps = 0
        self.held_still = False
        #: the camera's true offset from the gripper axis (dx, dy, dyaw in the wrist frame): the
        #: robot's perception assumes zero (Fig. 4.15's co-linear mounting)
        self.extrinsic = tuple(float(v) for v in extrinsic)
        dx, dy, dyaw = self.extrinsic
        m.cam_pos[sh["camera"]] = (dx, dy, 0.0)
        m.cam_quat[sh["camera"]] = (math.cos(dyaw / 2), 0.0, 0.0, math.sin(dyaw / 2))
        m.mat_specular[sh["bin_material"]] = scene.bin_specular
        m.vis.headlight.specular[:] = scene.ring_light
        self.clear = {i for i, a in enumerate(scene.alpha) if a < 1.0}
        # this layout's sizes, poses and materials into the shared model (same geom types at each index)
        for i, (o, g, j) in enumerate(zip(scene.objects, self._obj_geoms, sh["obj_qadr"], strict=True)):
            m.geom_rgba[g] = (*o.rgb, scene.alpha[i] if scene.alpha else 1.0)
            m.geom_group[g] = _CLEAR_GROUP if i in self.clear else 0
            m.geom_friction[g][0] = scene.friction[i] if scene.friction else 1.2
            b = self._obj_bodies[i]
            mass = scene.mass[i] if scene.mass else 0.08
            m.body_mass[b] = mass
            m.body_inertia[b] = _inertia(o.kind, o.size, mass)
            size = np.zeros(3)
            size[: len(o.size)] = o.size
            m.geom_size[g] = size
            ext = _half_extents(o.kind, size)
            m.geom_rbound[g] = float(np.linalg.norm(ext)) if o.kind == "box" else (
                size[0] + size[1] if o.kind == "capsule" else math.hypot(size[0], size[1]))
            m.geom_aabb[g] = np.concatenate([np.zeros(3), ext])
            self.data.qpos[j:j + 3] = o.pos
            self.data.qpos[j + 3:j + 7] = o.quat
            # the compiled layout's reference pose too: mj_setConst computes the solver's weights
            # there, so without it the physics would depend on which layout compiled the model
            m.body_pos[b], m.body_quat[b] = o.pos, o.quat
            m.qpos0[j:j + 3] = m.qpos_spring[j:j + 3] = o.pos
            m.qpos0[j + 3:j + 7] = m.qpos_spring[j + 3:j + 7] = o.quat
        # imaging pose, objects settled with the arm parked above them
        d = self.data
        mj.mj_setConst(m, d)  # the masses changed: the solver's scalings with them
        d.qpos[self._qadr["z"]] = IMAGING_HEIGHT
        d.qpos[self._qadr["fl"]] = d.qpos[self._qadr["fr"]] = FINGER_OPEN
        self._apply_setpoint()
        mj.mj_forward(m, d)
        n = int(round(settle / TIMESTEP)) if scene.condition == "cluttered" else 5
        mj.mj_step(m, d, nstep=n)
        d.qvel[:] = 0.0
        mj.mj_forward(m, d)
        self.time0 = float(d.time)
        self.initial_z = np.array([d.xpos[b][2] for b in self._obj_bodies])
        self.initial_xy = np.array([d.xpos[b][:2] for b in self._obj_bodies])
        self.collisions: list[tuple[int, str]] = []

    # -- state ------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        """Simulated seconds since the trial started (after settling)."""
        return float(self.data.time) - self.time0

    @property
    def pose(self) -> np.ndarray:
        """Arm pose ``(x, y, z, roll)`` (metres, radians; z = camera/palm height above the table)."""
        q = self.data.qpos
        a = self._qadr
        return np.array([q[a["x"]], q[a["y"]], q[a["z"]], q[a["roll"]]])

    @property
    def finger_opening(self) -> float:
        q = self.data.qpos
        return float(q[self._qadr["fl"]] + q[self._qadr["fr"]])

    def object_position(self, i: int) -> np.ndarray:
        """World position of object ``i`` (simulator ground truth: outcome detection only)."""
        return self.data.xpos[self._obj_bodies[i]].copy()

    def object_yaw_axes(self, i: int) -> np.ndarray:
        return self.data.xmat[self._obj_bodies[i]].reshape(3, 3).copy()

    # -- commands ---------------------------------------------------------------------------
    def command(self, vx: float = 0.0, vy: float = 0.0, vz: float = 0.0, wz: float = 0.0) -> None:
        """Arm velocity in the camera frame (m/s, rad/s); rotated into the world by the roll."""
        r = self.pose[3]
        c, s = math.cos(r), math.sin(r)
        self.velocity = np.array([c * vx - s * vy, s * vx + c * vy, vz, wz])
        self.held_still = False

    def hold(self) -> None:
        """Stop the arm where it is (the hold state of section 4.1.18)."""
        self.velocity = np.zeros(4)
        self.setpoint = self.pose.copy()
        self.held_still = True

    def set_gripper(self, closed: bool) -> None:
        self.gripper = -0.03 if closed else FINGER_OPEN

    def _apply_setpoint(self) -> None:
        c = self.data.ctrl
        c[0], c[1], c[2], c[3] = self.setpoint
        c[4] = c[5] = self.gripper

    def advance(self, periods: int = 1) -> None:
        """Run ``periods`` control periods (:data:`CONTROL_DT` each) under the current command,
        recording collisions (robot geoms touching the table or a non-target object)."""
        mj = self.mujoco
        sub = int(round(CONTROL_DT / TIMESTEP))
        lo = np.array([-0.3, -0.3, 0.12, -3.1])
        hi = np.array([0.3, 0.3, 0.6, 3.1])
        for _ in range(periods):
            self.setpoint = np.clip(self.setpoint + self.velocity * CONTROL_DT, lo, hi)
            self._apply_setpoint()
            mj.mj_step(self.model, self.data, nstep=sub)
            self.steps += sub
            self._check_contacts()

    def _check_contacts(self) -> None:
        d = self.data
        for k in range(d.ncon):
            c = d.contact[k]
            g1, g2 = int(c.geom1), int(c.geom2)
            if g1 in self._robot or g2 in self._robot:
                other = g2 if g1 in self._robot else g1
                if other == self._table:
                    self.collisions.append((-1, "table"))
                elif other in self._geom_to_obj:
                    self.collisions.append((self._geom_to_obj[other], "object"))

    def contacts_with(self, i: int) -> set[int]:
        """Finger geoms touching object ``i`` now."""
        d = self.data
        g = self._obj_geoms[i]
        out = set()
        for k in range(d.ncon):
            c = d.contact[k]
            g1, g2 = int(c.geom1), int(c.geom2)
            if g1 == g and g2 in self._fingers:
                out.add(g2)
            elif g2 == g and g1 in self._fingers:
                out.add(g1)
        return out

    # -- camera -----------------------------------------------------------------------------
    def frame(self, *, segmentation: bool = True, gripper: bool = False, depth: bool = True) -> CameraFrame:
        """Render the wrist camera (RGB, depth and, unless ``segmentation=False``, the ground-truth
        segmentation; an empty array then) at the current state.

        ``gripper=True`` renders the fingers too (the operator's HUD image: they occlude part of the
        view, as on a real wrist camera); the robot's perception renders without them (a real
        pipeline masks its own gripper). ``depth=False`` skips the depth pass (an empty array)."""
        mj = self.mujoco
        opt = self._opt_hud if gripper else self._opt
        # a GL context belongs to the thread that made it: one renderer per thread
        rs = self._shared.setdefault("renderers", {})
        r = rs.get(threading.get_ident())
        if r is None:
            r = rs[threading.get_ident()] = mj.Renderer(self.model, self.height, self.width)
        r.update_scene(self.data, camera="wrist", scene_option=opt)
        rgb = r.render().copy()
        if depth:
            r.enable_depth_rendering()
            r.update_scene(self.data, camera="wrist", scene_option=self._shared["opt_depth"])
            d = r.render().astype(np.float32)
            r.disable_depth_rendering()
        else:
            d = np.zeros((0, 0), np.float32)
        self.frames_rendered += 1
        if not segmentation:
            return CameraFrame(rgb, d, np.zeros((0, 0), np.int32), self.time, self.focal)
        r.enable_segmentation_rendering()
        r.update_scene(self.data, camera="wrist", scene_option=opt)
        raw = r.render()
        r.disable_segmentation_rendering()
        seg = np.full(rgb.shape[:2], -1, np.int32)
        is_geom = raw[..., 1] == int(mj.mjtObj.mjOBJ_GEOM)
        ids = raw[..., 0]
        for i, g in enumerate(self._obj_geoms):
            seg[is_geom & (ids == g)] = i
        return CameraFrame(rgb, d, seg, self.time, self.focal)

    def project(self, world_xyz, *, true_camera: bool = False) -> tuple[float, float, float]:
        """Image position ``(col, row)`` and depth of a world point in the wrist camera (pinhole).

        By default the camera is where the robot believes it is (on the gripper axis, Fig. 4.15);
        ``true_camera=True`` uses where it is (:attr:`extrinsic`): the outcome detector's view."""
        x, y, z, r = self.pose
        if true_camera and any(self.extrinsic):
            ex, ey, eyaw = self.extrinsic
            x, y = x + math.cos(r) * ex - math.sin(r) * ey, y + math.sin(r) * ex + math.cos(r) * ey
            r = r + eyaw
        p = np.asarray(world_xyz, float)
        dx, dy = p[0] - x, p[1] - y
        c, s = math.cos(r), math.sin(r)
        u, v = c * dx + s * dy, -s * dx + c * dy
        zc = z - p[2]
        if zc <= 1e-6:
            return (math.nan, math.nan, zc)
        cx, cy = (self.width - 1) / 2, (self.height - 1) / 2
        return (cx + self.focal * u / zc, cy - self.focal * v / zc, zc)

    def close(self) -> None:
        """Nothing to free per cell: the compiled model and its renderer are shared (see
        :func:`_shared_model`)."""


_SHARED: dict[tuple, tuple] = {}


def _inertia(kind: str, size, mass: float) -> np.ndarray:
    """Principal moments of a uniform solid ``kind`` of MuJoCo ``size`` and ``mass`` (MuJoCo's own
    formulas, so a reused model has the inertia a freshly compiled one would)."""
    if kind == "box":
        a, b, c = (float(v) for v in size[:3])
        return mass / 3.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    r, height = float(size[0]), 2.0 * float(size[1])
    if kind == "cylinder":
        side = mass * (3 * r * r + height * height) / 12.0
        return np.array([side, side, mass * r * r / 2.0])
    if kind == "capsule":  # a cylinder and two hemispheres, masses by volume
        sphere = mass * 4 * r / (4 * r + 3 * height)
        cyl = mass - sphere
        side = cyl * (3 * r * r + height * height) / 12.0 + 2 * sphere * r * r / 5.0 \
            + sphere * height * (3 * r + 2 * height) / 8.0
        return np.array([side, side, cyl * r * r / 2.0 + 2 * sphere * r * r / 5.0])
    raise ValueError(f"no inertia for geom kind {kind!r}")


def _half_extents(kind: str, size: np.ndarray) -> np.ndarray:
    if kind == "box":
        return np.array(size[:3], float)
    if kind == "capsule":
        return np.array([size[0], size[0], size[1] + size[0]])
    return np.array([size[0], size[0], size[1]])


def _shared_model(scene: CellScene, width: int, height: int):
    """One compiled model (and lazily one renderer) per object-type signature and resolution.

    Compiling MJCF and creating a GL context cost ~0.1 s each; a trial only changes the objects'
    sizes (``geom_size``, ``geom_rbound``, ``geom_aabb``) and poses (``qpos``), so the model is
    compiled once and reused; one renderer per thread. Per-process cache; a model is not shared
    between threads running at the same time (one cell per thread).
    """
    key = (os.getpid(), tuple(o.kind for o in scene.objects), width, height)  # a forked child builds its own
    got = _SHARED.get(key)
    if got is not None:
        return got
    mj = require("mujoco", "sim")
    m = mj.MjModel.from_xml_string(cell_xml(scene))
    G, B, J = mj.mjtObj.mjOBJ_GEOM, mj.mjtObj.mjOBJ_BODY, mj.mjtObj.mjOBJ_JOINT
    jid = {n: mj.mj_name2id(m, J, n) for n in ("x", "y", "z", "roll", "fl", "fr")}
    obj_geoms = [mj.mj_name2id(m, G, o.name) for o in scene.objects]
    obj_bodies = [mj.mj_name2id(m, B, o.name) for o in scene.objects]
    fingers = {mj.mj_name2id(m, G, n) for n in ("finger_l", "finger_r")}
    opt = mj.MjvOption()
    opt.geomgroup[_ROBOT_GROUP] = 0
    opt.geomgroup[_FINGER_GROUP] = 0
    opt.geomgroup[_CLEAR_GROUP] = 1
    opt_hud = mj.MjvOption()
    opt_hud.geomgroup[_ROBOT_GROUP] = 0
    opt_hud.geomgroup[_FINGER_GROUP] = 1
    opt_hud.geomgroup[_CLEAR_GROUP] = 1
    # the depth camera sees through clear objects and never sees the robot's own geoms
    opt_depth = mj.MjvOption()
    opt_depth.geomgroup[_ROBOT_GROUP] = 0
    opt_depth.geomgroup[_FINGER_GROUP] = 0
    opt_depth.geomgroup[_CLEAR_GROUP] = 0
    sh = {
        "qadr": {n: int(m.jnt_qposadr[j]) for n, j in jid.items()},
        "obj_geoms": obj_geoms,
        "obj_bodies": obj_bodies,
        "obj_qadr": [int(m.jnt_qposadr[m.body_jntadr[b]]) for b in obj_bodies],
        "geom_to_obj": {g: i for i, g in enumerate(obj_geoms)},
        "table": mj.mj_name2id(m, G, "table"),
        "fingers": fingers,
        "robot": fingers | {mj.mj_name2id(m, G, "palm")},
        "opt": opt,
        "opt_hud": opt_hud,
        "opt_depth": opt_depth,
        "camera": mj.mj_name2id(m, mj.mjtObj.mjOBJ_CAMERA, "wrist"),
        "bin_material": mj.mj_name2id(m, mj.mjtObj.mjOBJ_MATERIAL, "bin"),
    }
    if len(_SHARED) > 16:
        _SHARED.clear()
    _SHARED[key] = (m, sh)
    return m, sh
