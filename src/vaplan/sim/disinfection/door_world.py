"""The MuJoCo disinfection cell of thesis Ch. 5: a mobile manipulator, a door, a handle, a spray.

Model (ARNA, section 4.1; numbers ours where the thesis gives none):

- **Base**: holonomic (two slide joints and a yaw hinge), each joint a stiff position servo that
  integrates the commanded velocity, as Eq. 4.24 commands it. It carries a mast with the RGB-D
  camera (1.0 m up, looking forward) and the arm's shoulder.
- **Arm**: six revolute joints (shoulder yaw, shoulder pitch, elbow pitch, wrist pitch, wrist yaw,
  tool roll),
  gravity-compensated position servos; the tool is a spray nozzle whose axis is the last link's.
  Cartesian nozzle velocities (Eq. 4.25) become joint rates by damped least squares on MuJoCo's
  Jacobian, with the nozzle kept pointing at an aim point.
- **Door** with a **handle** of one of three types (:data:`HANDLE_TYPES`: lever, knob, pull bar) in a
  wall; door colour, handle finish and the light are randomised; the robot starts 1.5-2.1 m away,
  "facing towards the target" (5.1.1) within +-20 deg and +-25 cm.
- **A deployment's difficulty** (docs/disinfection_cell.md, "What makes the robot fail"): an
  active stereo depth camera (range noise growing with the square of the distance, correlated
  over the matcher's window; no depth on clipped highlights, dark finishes or under motion blur),
  auto exposure and white balance, clutter on the door (lock, closer, push plate, sign, hook), the
  door set back in its frame, and per trial a camera extrinsic error and arm encoder offsets the
  robot does not know (:meth:`DoorScene.clean` removes the scene's part, ``realistic=False`` the
  sensor's).
- **Faults from the physics**: any contact between a robot geom and the door, wall or handle is a
  collision (:attr:`DoorCell.collisions`); the spray dose is accumulated on sample points of the
  handle's surface by ray casts from the nozzle (:mod:`vaplan.sim.disinfection.coverage`).

World frame: x forward (towards the door), y left, z up; the door's face is the plane ``x = DOOR_X``.
Physics ``timestep = 0.01`` s, control at 20 Hz (:data:`CONTROL_DT`).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, replace

import numpy as np

from vaplan.errors import InputError, require

__all__ = [
    "HANDLE_TYPES",
    "DOOR_X",
    "CONTROL_DT",
    "READY",
    "TIMESTEP",
    "STANDOFF",
    "CAMERA_STANDOFF",
    "SPRAY_STANDOFF",
    "DoorScene",
    "DoorFrame",
    "DoorCell",
    "generate_door_scene",
    "facing_handle",
    "door_xml",
]

HANDLE_TYPES = ("lever", "knob", "bar")
#: The door's face, world x (m).
DOOR_X = 2.6
TIMESTEP = 0.01
CONTROL_DT = 0.05
#: The base's stand-off from the door after alignment (P2), metres: the arm reaches the handle.
STANDOFF = 0.85
#: The camera's distance to the door once aligned (base stand-off minus the camera's offset).
CAMERA_STANDOFF = STANDOFF - 0.09
#: Nozzle stand-off in front of the grip during coverage, metres.
SPRAY_STANDOFF = 0.10
#: Camera resolution and vertical field of view (deg).
WIDTH, HEIGHT, FOVY = 320, 240, 60.0
CAMERA_HEIGHT = 1.0
#: Arm link lengths (m): shoulder height above the base top, upper arm, forearm, wrist to nozzle.
SHOULDER_Z, UPPER, FORE, TOOL = 0.55, 0.40, 0.36, 0.12
#: The lever's grip centre beside its spindle (m, towards the door's hinge side).
LEVER_OFFSET = 0.055
#: Deployment difficulty (docs/disinfection_cell.md, "What makes the robot fail"): the chance of
#: each object on a trial's door besides the handle.
CLUTTER_P = {"lock": 0.6, "closer": 0.4, "plate": 0.4, "sign": 0.5, "hook": 0.3}
CLUTTER_KINDS = tuple(CLUTTER_P)
#: Extrinsic calibration error of the mast camera (standard deviations: per axis, deg and m).
CAMERA_ANGLE_ERROR_DEG, CAMERA_OFFSET_ERROR = 1.0, 0.003
#: The door's set-back in its frame: the wall's face this far (m, uniform) in front of the door's.
DOOR_RECESS = (0.0, 0.06)
#: Arm joint encoder offsets (standard deviation, deg).
JOINT_OFFSET_DEG = 1.0
#: White balance error (standard deviation of the red/blue gain).
WHITE_BALANCE_SD = 0.06
#: Wheel slip on the floor: per trial, the base's true motion is the commanded one scaled by
#: ``1 + s`` per axis (forward, sideways, yaw), ``s ~ N(0, WHEEL_SLIP_SD)`` (a holonomic base's
#: rollers slip most sideways); the odometry integrates the command.
WHEEL_SLIP_SD = (0.03, 0.08, 0.05)
#: Odometry noise: per control period, the true motion's relative error (white, per axis),
#: so the odometry's drift grows with the square root of the distance driven.
ODOMETRY_NOISE = 0.05
#: The depth camera is an active stereo pair (RealSense D4xx-like): depth noise
#: ``sigma_z = z^2 * STEREO_SUBPIXEL / (focal_px * STEREO_BASELINE)``, correlated over the
#: matcher's window (:data:`STEREO_WINDOW` pixels); no depth where the RGB is saturated (the
#: projector's pattern drowned in a highlight) or dark (absorbed), nor under motion blur.
STEREO_SUBPIXEL, STEREO_BASELINE, STEREO_WINDOW = 0.08, 0.055, 4
SATURATED, DARK = 250, 14
#: The door's and the walls' satin paint (MuJoCo's default specular is 0.5: glossy, under these
#: lamps half the door clipped white).
PAINT_SPECULAR = 0.15
#: The ceiling lamp's specular intensity (MuJoCo's default 0.3): a bare lamp's highlight on a
#: metal handle.
LAMP_SPECULAR = 2.0
#: Auto exposure: the gain that brings the frame's mean luminance to EXPOSURE_TARGET, within
#: EXPOSURE_RANGE; the exposure time (s) sets the motion blur.
EXPOSURE_TARGET, EXPOSURE_RANGE, EXPOSURE_S = 118.0, (0.8, 3.0), 1 / 30
_ROBOT, _ENV = 2, 1  # contype bits: robot geoms collide with the environment only
_HOME = np.array([0.0, -1.2, 2.4, -1.2, 0.0, 0.0])  # ready pose: nozzle forward, below the camera
#: The arm's ready pose (joint positions, rad): the nozzle forward, below the camera.
READY = _HOME


@dataclass(frozen=True)
class DoorScene:
    """One trial's layout: handle type and place, colours, light, the robot's start pose."""

    handle: str
    handle_y: float
    handle_z: float
    door_rgb: tuple[float, float, float]
    handle_rgb: tuple[float, float, float]
    light: tuple[float, float, float]
    start: tuple[float, float, float]  # base x, y, yaw
    seed: int | None = None
    #: Objects on the door besides the handle: ``(kind, y, z)``, kind in :data:`CLUTTER_KINDS`.
    clutter: tuple[tuple[str, float, float], ...] = ()
    #: The mast camera's mounting error against its nominal pose (this robot's extrinsic
    #: calibration error): yaw, pitch, roll (rad), x, y, z (m).
    camera_error: tuple[float, float, float, float, float, float] = (0.0,) * 6
    #: The arm's joint encoder offsets (rad): the robot's forward kinematics reads ``q + offset``.
    joint_offsets: tuple[float, ...] = (0.0,) * 6
    #: The camera's white balance error: red and blue channel gains ``(1 + wb, 1, 1 - wb)``.
    white_balance: float = 0.0
    #: How far the wall stands proud of the door's face (m): the door is set back in its frame.
    recess: float = 0.0
    #: The wheels' slip: the true base motion is the command scaled by ``1 + s`` (forward,
    #: sideways, yaw); the odometry does not know it.
    wheel_slip: tuple[float, float, float] = (0.0, 0.0, 0.0)
    #: Odometry noise: the true motion's relative error per control period (white, per axis).
    odometry_noise: float = 0.0

    def clean(self) -> DoorScene:
        """This layout without clutter, calibration errors or wheel slip (a lab door and a
        calibrated robot on a grippy floor)."""
        return replace(self, clutter=(), camera_error=(0.0,) * 6, joint_offsets=(0.0,) * 6, white_balance=0.0,
                       recess=0.0, wheel_slip=(0.0, 0.0, 0.0), odometry_noise=0.0)


def generate_door_scene(handle: str | None = None, *, seed: int | None = None) -> DoorScene:
    """A random layout (``handle`` fixes the type; otherwise one of :data:`HANDLE_TYPES`)."""
    if handle is not None and handle not in HANDLE_TYPES:
        raise InputError(f"unknown handle type {handle!r}; expected one of {', '.join(HANDLE_TYPES)}",
                         place="handle")
    rng = np.random.default_rng(seed)
    kind = handle or HANDLE_TYPES[int(rng.integers(len(HANDLE_TYPES)))]
    door = tuple(float(c) for c in rng.choice(
        [(0.62, 0.45, 0.30), (0.85, 0.84, 0.80), (0.35, 0.42, 0.55), (0.55, 0.60, 0.45), (0.70, 0.30, 0.25)]))
    finish = tuple(float(c) for c in rng.choice(
        [(0.75, 0.75, 0.78), (0.78, 0.62, 0.25), (0.12, 0.12, 0.13), (0.55, 0.55, 0.58)]))
    light = (float(rng.uniform(-1.0, 1.0)), float(rng.uniform(-1.0, 1.0)), float(rng.uniform(0.35, 0.6)))
    start = (float(DOOR_X - rng.uniform(1.5, 2.1)), float(rng.uniform(-0.25, 0.25)),
             float(math.radians(rng.uniform(-20, 20))))
    hy, hz = float(rng.uniform(-0.25, 0.25)), float(rng.uniform(0.92, 1.08))
    # the deployment's difficulty, from its own stream (the layouts above stay what they were)
    real = np.random.default_rng(None if seed is None else [int(seed), 7])
    clutter = []
    for kind_c, p in CLUTTER_P.items():
        if real.random() < p:
            if kind_c == "lock":  # a deadbolt / thumb-turn above the handle, on its spindle line
                cy, cz = hy + float(real.normal(0, 0.01)), hz + float(real.uniform(0.12, 0.22))
            elif kind_c == "closer":  # a door closer's body along the door's top
                cy, cz = float(real.uniform(-0.2, 0.2)), float(real.uniform(1.85, 1.93))
            elif kind_c == "plate":  # a steel push plate above the handle
                cy, cz = hy + float(real.normal(0, 0.02)), hz + float(real.uniform(0.28, 0.40))
            elif kind_c == "sign":  # a sign / sticker at eye level
                cy, cz = float(real.uniform(-0.25, 0.25)), float(real.uniform(1.45, 1.6))
            else:  # a coat hook: a second handle-like object
                cy, cz = float(real.uniform(-0.3, 0.3)), float(real.uniform(1.5, 1.7))
            clutter.append((kind_c, float(cy), float(cz)))
    cam = tuple(float(v) for v in np.concatenate([real.normal(0.0, math.radians(CAMERA_ANGLE_ERROR_DEG), 3),
                                                   real.normal(0.0, CAMERA_OFFSET_ERROR, 3)]))
    joints = tuple(float(v) for v in real.normal(0.0, math.radians(JOINT_OFFSET_DEG), 6))
    wb = float(real.normal(0.0, WHITE_BALANCE_SD))
    recess = float(real.uniform(*DOOR_RECESS))
    slip = tuple(float(v) for v in real.normal(0.0, WHEEL_SLIP_SD))
    return DoorScene(kind, hy, hz, door, finish, light, start, seed, tuple(clutter), cam, joints, wb,  # type: ignore[arg-type]
                     recess, slip, ODOMETRY_NOISE)  # type: ignore[arg-type]


def facing_handle(scene: DoorScene) -> DoorScene:
    """``scene`` with the robot's start yaw turned so the mast camera looks at the handle (its
    position unchanged): a live operator's first view is the door, not the wall beside it."""
    x, y, _ = scene.start
    return replace(scene, start=(x, y, math.atan2(scene.handle_y - y, DOOR_X - x)))


def _rgba(c) -> str:
    return " ".join(f"{v:.3f}" for v in c) + " 1"


def _handle_geoms(scene: DoorScene) -> str:
    """The handle as geoms named ``handle_*`` (all in the door's frame, protruding towards -x)."""
    x, y, z = DOOR_X, scene.handle_y, scene.handle_z
    rgba = _rgba(scene.handle_rgb)
    att = f'rgba="{rgba}" contype="0" conaffinity="{_ROBOT}" material="metal"'
    out = [f'<geom name="handle_rose" type="cylinder" size="0.032 0.006" pos="{x - 0.006:.4f} {y:.4f} {z:.4f}" '
           f'zaxis="1 0 0" {att}/>']
    if scene.handle == "lever":
        out.append(f'<geom name="handle_stem" type="cylinder" size="0.011 0.025" pos="{x - 0.037:.4f} {y:.4f} {z:.4f}" '
                   f'zaxis="1 0 0" {att}/>')
        out.append(f'<geom name="handle_lever" type="capsule" size="0.012 0.06" pos="{x - 0.066:.4f} {y - LEVER_OFFSET:.4f} {z:.4f}" '
                   f'zaxis="0 1 0" {att}/>')
    elif scene.handle == "knob":
        out.append(f'<geom name="handle_stem" type="cylinder" size="0.012 0.02" pos="{x - 0.032:.4f} {y:.4f} {z:.4f}" '
                   f'zaxis="1 0 0" {att}/>')
        out.append(f'<geom name="handle_knob" type="sphere" size="0.03" pos="{x - 0.075:.4f} {y:.4f} {z:.4f}" {att}/>')
    else:
        for dz in (-0.13, 0.13):
            out.append(f'<geom name="handle_post{"a" if dz < 0 else "b"}" type="cylinder" size="0.01 0.025" '
                       f'pos="{x - 0.031:.4f} {y:.4f} {z + dz:.4f}" zaxis="1 0 0" {att}/>')
        out.append(f'<geom name="handle_bar" type="capsule" size="0.013 0.15" pos="{x - 0.066:.4f} {y:.4f} {z:.4f}" {att}/>')
    return "".join(out)


def _clutter_geoms(scene: DoorScene) -> str:
    """The other objects on the door (named ``clutter_*``: the robot collides with them, the
    judge does not take them for the handle)."""
    x = DOOR_X
    env = f'contype="0" conaffinity="{_ROBOT}"'
    out = []
    for k, (kind, y, z) in enumerate(scene.clutter):
        n = f"clutter_{kind}{k}"
        if kind == "lock":
            rgba = _rgba(scene.handle_rgb)
            out.append(f'<geom name="{n}" type="cylinder" size="0.022 0.005" pos="{x - 0.005:.4f} {y:.4f} {z:.4f}" '
                       f'zaxis="1 0 0" rgba="{rgba}" material="metal" {env}/>')
            out.append(f'<geom name="{n}t" type="box" size="0.009 0.016 0.006" pos="{x - 0.019:.4f} {y:.4f} {z:.4f}" '
                       f'rgba="{rgba}" material="metal" {env}/>')
        elif kind == "closer":
            out.append(f'<geom name="{n}" type="box" size="0.03 0.14 0.03" pos="{x - 0.03:.4f} {y:.4f} {z:.4f}" '
                       f'rgba="0.6 0.6 0.62 1" material="metal" {env}/>')
        elif kind == "plate":
            out.append(f'<geom name="{n}" type="box" size="0.0015 0.05 0.14" pos="{x - 0.0015:.4f} {y:.4f} {z:.4f}" '
                       f'rgba="0.82 0.82 0.85 1" material="metal" {env}/>')
        elif kind == "sign":
            out.append(f'<geom name="{n}" type="box" size="0.0015 0.12 0.07" pos="{x - 0.0015:.4f} {y:.4f} {z:.4f}" '
                       f'rgba="0.95 0.95 0.92 1" {env}/>')
            out.append(f'<geom name="{n}t" type="box" size="0.0005 0.08 0.012" pos="{x - 0.0035:.4f} {y:.4f} {z + 0.02:.4f}" '
                       f'rgba="0.8 0.1 0.1 1" {env}/>')
        else:  # hook
            out.append(f'<geom name="{n}" type="capsule" size="0.008 0.025" pos="{x - 0.03:.4f} {y:.4f} {z:.4f}" '
                       f'zaxis="1 0 0" rgba="0.2 0.2 0.22 1" material="metal" {env}/>')
            out.append(f'<geom name="{n}t" type="capsule" size="0.008 0.02" pos="{x - 0.055:.4f} {y:.4f} {z + 0.02:.4f}" '
                       f'rgba="0.2 0.2 0.22 1" material="metal" {env}/>')
    return "".join(out)


def _camera_pose(scene: DoorScene) -> str:
    """The mast camera's ``pos`` and ``xyaxes`` in the base frame, with its mounting error."""
    yaw, pitch, roll, dx, dy, dz = scene.camera_error
    cz, sz, cy, sy, cx, sx = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch), math.cos(roll), math.sin(roll)
    R = (np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]]) @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
         @ np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]))
    xa, ya = R @ np.array([0.0, -1.0, 0.0]), R @ np.array([0.0, 0.0, 1.0])
    return (f'pos="{0.09 + dx:.5f} {dy:.5f} {CAMERA_HEIGHT + dz:.5f}" '
            f'xyaxes="{xa[0]:.6f} {xa[1]:.6f} {xa[2]:.6f} {ya[0]:.6f} {ya[1]:.6f} {ya[2]:.6f}"')


def door_xml(scene: DoorScene) -> str:
    """MJCF of the cell for ``scene``."""
    lx, ly, lz = scene.light
    env = f'contype="0" conaffinity="{_ROBOT}"'
    rob = f'contype="{_ROBOT}" conaffinity="0"'
    door = _rgba(scene.door_rgb)
    return f"""<mujoco model="disinfection_cell">
  <compiler angle="radian"/>
  <option timestep="{TIMESTEP}" integrator="implicitfast" gravity="0 0 -9.81"/>
  <visual><global offwidth="640" offheight="480"/><map znear="0.02" zfar="6"/>
    <headlight ambient="0.2 0.2 0.2" diffuse="0.2 0.2 0.2" specular="0 0 0"/></visual>
  <asset>
    <material name="metal" specular="1.0" shininess="0.25"/>
    <material name="paint" specular="{PAINT_SPECULAR}" shininess="0.3"/>
    <texture name="floor" type="2d" builtin="checker" rgb1="0.55 0.55 0.52" rgb2="0.48 0.48 0.46" width="64" height="64"/>
    <material name="floor" texture="floor" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light pos="{DOOR_X - 1.5 + lx:.3f} {ly:.3f} 2.6" dir="{1.5 - lx:.3f} {-ly:.3f} -1.6" diffuse="{lz:.3f} {lz:.3f} {lz:.3f}" specular="{LAMP_SPECULAR} {LAMP_SPECULAR} {LAMP_SPECULAR}" castshadow="false"/>
    <light pos="{DOOR_X - 2.4:.3f} {-0.6 * ly:.3f} 2.6" dir="2.4 {0.6 * ly:.3f} -1.6" diffuse="{0.5 * lz:.3f} {0.5 * lz:.3f} {0.5 * lz:.3f}" specular="{LAMP_SPECULAR} {LAMP_SPECULAR} {LAMP_SPECULAR}" castshadow="false"/>
    <geom name="floor" type="plane" size="5 5 0.05" material="floor" contype="0" conaffinity="0"/>
    <geom name="door" type="box" size="0.02 0.45 1.0" pos="{DOOR_X + 0.02} 0 1.0" rgba="{door}" material="paint" {env}/>
    <geom name="wall_l" material="paint" type="box" size="0.05 1.5 1.2" pos="{DOOR_X + 0.05 - scene.recess:.4f} 1.95 1.2" rgba="0.88 0.87 0.84 1" {env}/>
    <geom name="wall_r" material="paint" type="box" size="0.05 1.5 1.2" pos="{DOOR_X + 0.05 - scene.recess:.4f} -1.95 1.2" rgba="0.88 0.87 0.84 1" {env}/>
    <geom name="lintel" material="paint" type="box" size="0.05 0.45 0.1" pos="{DOOR_X + 0.05 - scene.recess:.4f} 0 2.1" rgba="0.88 0.87 0.84 1" {env}/>
    {_handle_geoms(scene)}
    {_clutter_geoms(scene)}
    <body name="base" pos="0 0 0">
      <joint name="bx" type="slide" axis="1 0 0" range="-1 {DOOR_X}" damping="50" armature="5"/>
      <joint name="by" type="slide" axis="0 1 0" range="-2 2" damping="50" armature="5"/>
      <joint name="byaw" type="hinge" axis="0 0 1" range="-3.2 3.2" damping="20" armature="2"/>
      <geom name="chassis" type="box" size="0.30 0.24 0.15" pos="0 0 0.17" rgba="0.25 0.3 0.35 1" mass="40" {rob}/>
      <geom name="mast" type="box" size="0.03 0.03 0.45" pos="0.05 0 0.77" rgba="0.3 0.3 0.3 1" mass="2" {rob}/>
      <camera name="rgbd" {_camera_pose(scene)} fovy="{FOVY}"/>
      <body name="shoulder" pos="0.2 -0.22 {SHOULDER_Z}" gravcomp="1">
        <joint name="j1" type="hinge" axis="0 0 1" range="-1.6 1.6" damping="3" armature="0.1"/>
        <geom name="turret" type="cylinder" size="0.05 0.04" rgba="0.2 0.2 0.22 1" mass="1" contype="0" conaffinity="0"/>
        <body name="upper" pos="0 0 0.05" gravcomp="1">
          <joint name="j2" type="hinge" axis="0 1 0" range="-2.2 1.2" damping="3" armature="0.1"/>
          <geom name="upper" type="capsule" fromto="0 0 0 {UPPER} 0 0" size="0.035" rgba="0.75 0.75 0.78 1" mass="1.2" {rob}/>
          <body name="fore" pos="{UPPER} 0 0" gravcomp="1">
            <joint name="j3" type="hinge" axis="0 1 0" range="-2.6 2.6" damping="2" armature="0.05"/>
            <geom name="fore" type="capsule" fromto="0 0 0 {FORE} 0 0" size="0.03" rgba="0.75 0.75 0.78 1" mass="0.8" {rob}/>
            <body name="wrist" pos="{FORE} 0 0" gravcomp="1">
              <joint name="j4" type="hinge" axis="0 1 0" range="-2.2 2.2" damping="1" armature="0.02"/>
              <geom name="wrist" type="sphere" size="0.03" rgba="0.2 0.2 0.22 1" mass="0.2" contype="0" conaffinity="0"/>
              <body name="yawlink" pos="0 0 0" gravcomp="1">
              <joint name="j5" type="hinge" axis="0 0 1" range="-2.8 2.8" damping="0.5" armature="0.01"/>
              <geom name="yawlink" type="sphere" size="0.02" mass="0.1" contype="0" conaffinity="0" rgba="0.2 0.2 0.22 1"/>
              <body name="tool" pos="0 0 0" gravcomp="1">
                <joint name="j6" type="hinge" axis="1 0 0" range="-3.1 3.1" damping="0.5" armature="0.01"/>
                <geom name="nozzle" type="capsule" fromto="0 0 0 {TOOL - 0.035} 0 0" size="0.018" rgba="0.15 0.45 0.75 1" mass="0.3" {rob}/>
                <site name="nozzle" pos="{TOOL} 0 0" size="0.005"/>
              </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="abx" joint="bx" kp="20000" kv="2000" ctrlrange="-1 {DOOR_X}"/>
    <position name="aby" joint="by" kp="20000" kv="2000" ctrlrange="-2 2"/>
    <position name="abyaw" joint="byaw" kp="8000" kv="800" ctrlrange="-3.2 3.2"/>
    <position name="a1" joint="j1" kp="400" kv="30" ctrlrange="-1.6 1.6"/>
    <position name="a2" joint="j2" kp="400" kv="30" ctrlrange="-2.2 1.2"/>
    <position name="a3" joint="j3" kp="300" kv="20" ctrlrange="-2.6 2.6"/>
    <position name="a4" joint="j4" kp="100" kv="6" ctrlrange="-2.2 2.2"/>
    <position name="a5" joint="j5" kp="30" kv="2" ctrlrange="-2.8 2.8"/>
    <position name="a6" joint="j6" kp="10" kv="1" ctrlrange="-3.1 3.1"/>
  </actuator>
</mujoco>"""


def _channel_max(img: np.ndarray) -> np.ndarray:
    """The brightest channel per pixel (``img.max(axis=2)``, several times faster on uint8)."""
    return np.maximum(np.maximum(img[..., 0], img[..., 1]), img[..., 2])


@dataclass(frozen=True)
class DoorFrame:
    """An RGB-D frame of the mast camera: RGB (uint8), depth (m along the optical axis, float32,
    with the camera's artefacts: 0 where the sensor returned nothing), the time it was taken.
    ``rgb`` or ``depth`` is None when :meth:`DoorCell.frame` was asked to skip it."""

    rgb: np.ndarray | None
    depth: np.ndarray | None
    time: float
    focal: float

    @property
    def shape(self) -> tuple[int, int]:
        return (self.depth if self.depth is not None else self.rgb).shape[:2]  # type: ignore[union-attr]


class DoorCell:
    """One simulated disinfection cell (model, data, lazy renderer) and its command interface.

    Commands, shared by the autonomous modules and the (simulated or live) operators:
    :meth:`drive` (base velocity in the base frame: forward, left, yaw rate), :meth:`reach`
    (nozzle velocity in the base frame and an aim point), :meth:`advance` (run control periods),
    :meth:`hold`. Readings: :meth:`frame` (camera), :attr:`base_pose`, :attr:`nozzle`,
    :attr:`nozzle_axis` (the robot's own odometry and kinematics), :attr:`time`.
    """

    def __init__(self, scene: DoorScene, *, width: int = WIDTH, height: int = HEIGHT,
                 dropout: float = 0.02, glare: float = 0.0, seed: int = 0, realistic: bool = True) -> None:
        self.mujoco = mj = require("mujoco", "sim")
        self.scene = scene
        self.model = mj.MjModel.from_xml_string(door_xml(scene))
        self.data = mj.MjData(self.model)
        self.width, self.height = width, height
        self.dropout = dropout
        self.glare = glare
        #: The sensor's realism (stereo noise, saturation / dark holes, auto exposure, motion blur);
        #: False: the idealised depth camera (Gaussian noise, edge and random holes only).
        self.realistic = realistic
        self.rng = np.random.default_rng(seed)
        m = self.model
        J, G, S = mj.mjtObj.mjOBJ_JOINT, mj.mjtObj.mjOBJ_GEOM, mj.mjtObj.mjOBJ_SITE
        self._qadr = {n: int(m.jnt_qposadr[mj.mj_name2id(m, J, n)]) for n in ("bx", "by", "byaw", "j1", "j2", "j3", "j4", "j5", "j6")}
        self._dof = {n: int(m.jnt_dofadr[mj.mj_name2id(m, J, n)]) for n in ("j1", "j2", "j3", "j4", "j5", "j6")}
        self._dof_base = [int(m.jnt_dofadr[mj.mj_name2id(m, J, n)]) for n in ("bx", "by", "byaw")]
        self._site = mj.mj_name2id(m, S, "nozzle")
        self._cam = mj.mj_name2id(m, mj.mjtObj.mjOBJ_CAMERA, "rgbd")
        names = [mj.mj_id2name(m, G, g) for g in range(m.ngeom)]
        self.handle_geoms = {g for g, n in enumerate(names) if n and n.startswith("handle_")}
        self._env = ({g for g, n in enumerate(names) if n in ("door", "wall_l", "wall_r", "lintel")} | self.handle_geoms
                     | {g for g, n in enumerate(names) if n and n.startswith("clutter_")})
        self._robot = {g for g, n in enumerate(names) if n in ("chassis", "mast", "upper", "fore", "nozzle")}
        self._names = names
        self.focal = 0.5 * height / math.tan(math.radians(FOVY) / 2)
        self.base_set = np.array(scene.start, float)
        #: The robot's odometry: the commanded base motion integrated (the true pose is
        #: :attr:`base_pose_true`; they part with the wheels' slip and the odometry noise).
        self.odom = np.array(scene.start, float)
        self.arm_set = _HOME.copy()
        self.base_vel = np.zeros(3)
        self.nozzle_vel = np.zeros(3)
        self.aim: np.ndarray | None = None
        self.frames_rendered = 0
        self.collisions: list[str] = []
        self.collided_parts: list[str] = []
        self.spraying = False
        d = self.data
        for k, n in enumerate(("bx", "by", "byaw")):
            d.qpos[self._qadr[n]] = scene.start[k]
        for k, n in enumerate(("j1", "j2", "j3", "j4", "j5", "j6")):
            d.qpos[self._qadr[n]] = _HOME[k]
        self._apply()
        mj.mj_forward(m, d)
        self.time0 = float(d.time)
        self._renderer = None
        self._thread = None
        self._fk = None
        self._fk_time = -1.0
        from vaplan.sim.disinfection.coverage import DoseMap

        self.dose = DoseMap.for_cell(self)

    # -- state ------------------------------------------------------------------------------
    @property
    def time(self) -> float:
        return float(self.data.time) - self.time0

    @property
    def base_pose(self) -> np.ndarray:
        """Base ``(x, y, yaw)`` in the world as the robot's odometry has it (what the robot and
        the operator act on; :attr:`base_pose_true` is where it is)."""
        return self.odom.copy()

    @property
    def base_pose_true(self) -> np.ndarray:
        """Base ``(x, y, yaw)`` in the world (simulator ground truth: the judge, the renderer)."""
        q = self.data.qpos
        return np.array([q[self._qadr["bx"]], q[self._qadr["by"]], q[self._qadr["byaw"]]])

    def _belief(self):
        """The robot's forward kinematics: the joints as its encoders read them (``q + offset``)."""
        if not any(self.scene.joint_offsets):
            return self.data
        if self._fk_time != self.data.time or self._fk is None:
            mj = self.mujoco
            if self._fk is None:
                self._fk = mj.MjData(self.model)
            self._fk.qpos[:] = self.data.qpos
            for k, n in enumerate(("j1", "j2", "j3", "j4", "j5", "j6")):
                self._fk.qpos[self._qadr[n]] += self.scene.joint_offsets[k]
            mj.mj_kinematics(self.model, self._fk)
            self._fk_time = self.data.time
        return self._fk

    @property
    def nozzle(self) -> np.ndarray:
        """Nozzle tip, world coordinates, as the robot's forward kinematics and odometry put it
        (its encoders' offsets included; :attr:`nozzle_true` is where it is)."""
        return self.to_world(self.to_base(self._belief().site_xpos[self._site], true=True))

    @property
    def nozzle_axis(self) -> np.ndarray:
        """Unit spray direction, world coordinates (the robot's forward kinematics and odometry)."""
        return self._turn(self._belief().site_xmat[self._site].reshape(3, 3)[:, 0], self.odom[2] - self.base_pose_true[2])

    @staticmethod
    def _turn(v, angle: float) -> np.ndarray:
        """``v`` turned by ``angle`` about the vertical."""
        c, s = math.cos(angle), math.sin(angle)
        return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])

    @property
    def nozzle_true(self) -> np.ndarray:
        """Nozzle tip, world coordinates (simulator ground truth: the spray, the judge)."""
        return self.data.site_xpos[self._site].copy()

    @property
    def nozzle_axis_true(self) -> np.ndarray:
        return self.data.site_xmat[self._site].reshape(3, 3)[:, 0].copy()

    def to_base(self, p_world, *, true: bool = False) -> np.ndarray:
        """A world point in the base frame (x forward, y left, z up), by the odometry (``true``:
        by the true pose, the judge's)."""
        x, y, yaw = self.base_pose_true if true else self.odom
        p = np.asarray(p_world, float)
        c, s = math.cos(yaw), math.sin(yaw)
        dx, dy = p[0] - x, p[1] - y
        return np.array([c * dx + s * dy, -s * dx + c * dy, p[2]])

    def to_world(self, p_base) -> np.ndarray:
        """A base-frame point in the world, by the odometry."""
        x, y, yaw = self.odom
        p = np.asarray(p_base, float)
        c, s = math.cos(yaw), math.sin(yaw)
        return np.array([x + c * p[0] - s * p[1], y + s * p[0] + c * p[1], p[2]])

    def handle_center(self) -> np.ndarray:
        """The handle's grip centre (simulator ground truth: the judge and tests only)."""
        sc = self.scene
        if sc.handle == "lever":
            return np.array([DOOR_X - 0.066, sc.handle_y - LEVER_OFFSET, sc.handle_z])
        return np.array([DOOR_X - 0.066 if sc.handle == "bar" else DOOR_X - 0.075, sc.handle_y, sc.handle_z])

    # -- commands ---------------------------------------------------------------------------
    def drive(self, forward: float = 0.0, left: float = 0.0, yaw_rate: float = 0.0) -> None:
        """Base velocity in the base frame (m/s, rad/s)."""
        self.base_vel = np.array([forward, left, yaw_rate], float)

    def reach(self, velocity=(0.0, 0.0, 0.0), aim=None) -> None:
        """Nozzle velocity in the base frame (m/s); ``aim`` (world point) keeps the nozzle pointed."""
        self.nozzle_vel = np.asarray(velocity, float)
        if aim is not None:
            self.aim = np.asarray(aim, float)

    def hold(self) -> None:
        self.base_vel = np.zeros(3)
        self.nozzle_vel = np.zeros(3)
        self.spraying = False

    def home_arm(self) -> None:
        """Put the arm in its ready pose (:data:`READY`) at once (no motion, no time)."""
        self._place_arm(_HOME)

    def stow_arm(self) -> None:
        """Put the arm in its travel pose (:data:`~vaplan.sim.disinfection.door_arm.STOW`: folded
        beside the mast, out of the camera's picture) at once: a trial's start."""
        from vaplan.sim.disinfection.door_arm import STOW

        self._place_arm(STOW)

    def _place_arm(self, q: np.ndarray) -> None:
        self.arm_set = np.array(q, float)
        for k, n in enumerate(("j1", "j2", "j3", "j4", "j5", "j6")):
            self.data.qpos[self._qadr[n]] = q[k]
            self.data.qvel[self._dof[n]] = 0.0
        self.aim = None
        self.mujoco.mj_forward(self.model, self.data)

    def nozzle_speed_true(self) -> float:
        """The nozzle's true linear speed (m/s, simulator ground truth: the settling check)."""
        mj = self.mujoco
        v = np.zeros(6)
        mj.mj_objectVelocity(self.model, self.data, mj.mjtObj.mjOBJ_SITE, self._site, v, 0)
        return float(np.linalg.norm(v[3:]))

    def _apply(self) -> None:
        c = self.data.ctrl
        c[0:3] = self.base_set
        c[3:9] = self.arm_set

    def _arm_rates(self) -> np.ndarray:
        """Joint rates for the commanded nozzle velocity and aim (damped least squares)."""
        mj, m, d = self.mujoco, self.model, self.data
        jacp = np.zeros((3, m.nv))
        jacr = np.zeros((3, m.nv))
        mj.mj_jacSite(m, d, jacp, jacr, self._site)
        cols = [self._dof[n] for n in ("j1", "j2", "j3", "j4", "j5", "j6")]
        yaw = self.base_pose_true[2]  # the Jacobian is in the simulator's world
        c, s = math.cos(yaw), math.sin(yaw)
        v = self.nozzle_vel
        v_world = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])
        rows = [jacp[:, cols]]
        target = [v_world]
        if self.aim is not None:
            axis = self.nozzle_axis
            want = self.aim - self.nozzle
            n = float(np.linalg.norm(want))
            if n > 1e-6:
                err = np.cross(axis, want / n)  # rotation that turns the axis onto the aim (odometry world)
                rate = 1.5 * self._turn(err, yaw - self.odom[2])
                rn = float(np.linalg.norm(rate))
                if rn > 0.6:
                    rate *= 0.6 / rn
                rows.append(0.3 * jacr[:, cols])  # position first: pointing is the secondary task
                target.append(0.3 * rate)
        A = np.vstack(rows)
        b = np.concatenate(target)
        lam = 0.02
        return A.T @ np.linalg.solve(A @ A.T + lam * np.eye(A.shape[0]), b)

    def advance(self, periods: int = 1) -> None:
        """Run ``periods`` control periods under the current commands: integrate the setpoints,
        step the physics, record collisions and, while spraying, the dose."""
        mj = self.mujoco
        sub = int(round(CONTROL_DT / TIMESTEP))
        lo = np.array([-1.6, -2.2, -2.6, -2.2, -2.8, -3.1])
        hi = np.array([1.6, 1.2, 2.6, 2.2, 2.8, 3.1])
        slip = np.asarray(self.scene.wheel_slip, float)
        noise = self.scene.odometry_noise
        for _ in range(periods):
            f, lft, w = self.base_vel
            if f or lft or w:
                yaw = self.odom[2]
                c, s = math.cos(yaw), math.sin(yaw)
                self.odom = self.odom + CONTROL_DT * np.array([c * f - s * lft, s * f + c * lft, w])
                true = self.base_vel * (1.0 + slip)
                if noise > 0:
                    true = true * (1.0 + noise * self.rng.standard_normal(3))
                f, lft, w = true
                yaw = self.base_set[2]
                c, s = math.cos(yaw), math.sin(yaw)
                self.base_set = self.base_set + CONTROL_DT * np.array([c * f - s * lft, s * f + c * lft, w])
            if np.any(self.nozzle_vel) or self.aim is not None:
                self.arm_set = np.clip(self.arm_set + CONTROL_DT * self._arm_rates(), lo, hi)
            self._apply()
            mj.mj_step(self.model, self.data, nstep=sub)
            self._check_contacts()
            if self.spraying:
                self.dose.expose(self, CONTROL_DT)

    def _check_contacts(self) -> None:
        d = self.data
        for k in range(d.ncon):
            con = d.contact[k]
            g1, g2 = int(con.geom1), int(con.geom2)
            if (g1 in self._robot and g2 in self._env) or (g2 in self._robot and g1 in self._env):
                other, mine = (g2, g1) if g1 in self._robot else (g1, g2)
                self.collisions.append(self._names[other] or "environment")
                self.collided_parts.append(self._names[mine] or "robot")

    # -- camera -----------------------------------------------------------------------------
    def frame(self, renderer=None, *, rgb: bool = True, depth: bool = True) -> DoorFrame:
        """Render the mast camera. Depth carries RealSense-like artefacts: no return (0) at depth
        edges and in random clusters covering about ``dropout`` of the frame, and noise growing
        with the square of the distance. ``rgb=False`` / ``depth=False`` skip that image (its
        field is None): a reader that needs one of them pays for one render. ``renderer``: a
        ``mujoco.Renderer`` of this model to use instead of the cell's own (a viewer rendering
        from another thread, e.g. a live HUD)."""
        if renderer is None and (self._renderer is None or self._thread != threading.get_ident()):
            # no multisampling: a camera's pixels are not anti-aliased, and software GL renders
            # a multisampled buffer at twice the cost
            from vaplan.sim.disinfection.door_render import CameraRenderer

            q = self.model.vis.quality
            samples, q.offsamples = q.offsamples, 0
            try:  # the render context is shared with this thread's other cells (door_render)
                self._renderer = CameraRenderer(self.model, self.height, self.width)
            finally:
                q.offsamples = samples
            self._thread = threading.get_ident()
        r = renderer if renderer is not None else self._renderer
        r.update_scene(self.data, camera="rgbd")
        want_rgb = rgb or self.glare > 0 or (depth and self.realistic)
        want_depth = depth or self.glare > 0
        raw = None
        if want_rgb and want_depth and hasattr(r, "render_rgbd"):
            img, raw = r.render_rgbd()  # one pass for both images
        else:
            img = r.render().copy() if want_rgb else None
        blur = self._blur_px()
        if img is not None and self.realistic:
            img = self._expose(img, blur)
        z = None
        if want_depth:
            if raw is None:
                r.enable_depth_rendering()
                raw = r.render().astype(np.float32)
                r.disable_depth_rendering()
            z = self._artefacts(raw, img if self.realistic else None, blur)
        self.frames_rendered += 1
        if self.glare > 0:
            self._apply_glare(r, img, z)
        return DoorFrame(img if rgb else None, z if depth else None, self.time, self.focal)

    def _blur_px(self) -> float:
        """Motion blur (pixels) of a frame taken now: the camera's sweep during the exposure, from
        the base's true velocity (turning and sideways motion; the distance to the door sets how
        far a sideways motion moves the image)."""
        q = self.data.qvel
        yaw_rate = abs(float(q[self._dof_base[2]]))
        pose = self.base_pose_true
        yaw = pose[2]
        vx, vy = float(q[self._dof_base[0]]), float(q[self._dof_base[1]])
        lateral = abs(-math.sin(yaw) * vx + math.cos(yaw) * vy)
        dist = max(0.3, DOOR_X - pose[0] - 0.09)
        return EXPOSURE_S * self.focal * (yaw_rate + lateral / dist)

    def _expose(self, img: np.ndarray, blur: float) -> np.ndarray:
        """The camera's auto exposure (gain to a target mean luminance: a dark scene is brightened
        and its highlights saturate), white balance error and motion blur along the image rows."""
        f = img.astype(np.float32)
        clipped = _channel_max(img) >= 254  # the renderer's full scale: a highlight beyond it stays clipped
        lum = float(f.mean())
        gain = float(np.clip(EXPOSURE_TARGET / max(lum, 1.0), *EXPOSURE_RANGE))
        wb = self.scene.white_balance
        f *= np.array([gain * (1 + wb), gain, gain * (1 - wb)], np.float32)
        f[clipped] = 255.0
        n = int(round(blur))
        if n >= 2:
            from scipy import ndimage

            f = ndimage.uniform_filter1d(f, n, axis=1, mode="nearest")
        return np.clip(f, 0, 255).astype(np.uint8)

    def depth_at(self, cols, rows) -> np.ndarray:
        """The depth camera at pixels ``(cols, rows)`` without rendering a frame: optical-axis
        depth (m) by ray casts from the camera through those pixels, with the frame's distance
        noise; 0 where the sensor returns nothing (no surface within its range). For readers of a
        few pixels (the HUD's distance readouts, the depth under a click)."""
        mj = self.mujoco
        cols = np.asarray(cols, float).ravel()
        rows = np.asarray(rows, float).ravel()
        cx, cy = (self.width - 1) / 2, (self.height - 1) / 2
        d_cam = np.stack([(cols - cx) / self.focal, (cy - rows) / self.focal, -np.ones(len(cols))], axis=1)
        n = np.linalg.norm(d_cam, axis=1)
        dirs = (d_cam / n[:, None]) @ self.data.cam_xmat[self._cam].reshape(3, 3).T
        geomid = np.full(len(cols), -1, np.int32)
        dist = np.zeros(len(cols))
        mj.mj_multiRay(self.model, self.data, self.data.cam_xpos[self._cam].copy(), np.ascontiguousarray(dirs).ravel(),
                       None, 1, -1, geomid, dist, None, len(cols), 6.0)
        z = np.where(geomid >= 0, dist / n, 0.0)
        sig = STEREO_SUBPIXEL / (self.focal * STEREO_BASELINE) if self.realistic else 0.002
        z = z + self.rng.normal(0.0, 1.0, z.shape) * (sig * z * z)
        z[(geomid < 0) | (z >= 5.9)] = 0.0
        return z.astype(np.float32)

    def _apply_glare(self, r, rgb: np.ndarray, z: np.ndarray) -> None:
        """Glare on the handle's finish (a shiny handle under a strong light): that fraction of its
        pixels return no depth and its colour washes out towards white (what the robot's depth
        and the operator's eyes both suffer). The handle's pixels come from the renderer's
        segmentation: this is the simulated sensor, not a module's knowledge."""
        mj = self.mujoco
        r.enable_segmentation_rendering()
        r.update_scene(self.data, camera="rgbd")
        seg = r.render()
        r.disable_segmentation_rendering()
        on = (seg[..., 1] == int(mj.mjtObj.mjOBJ_GEOM)) & np.isin(seg[..., 0], list(self.handle_geoms))
        z[on & (self.rng.random(z.shape) < self.glare)] = 0.0
        w = min(0.85, 1.5 * self.glare)
        rgb[on] = (rgb[on] * (1 - w) + 255 * w).astype(np.uint8)

    def _artefacts(self, depth: np.ndarray, img: np.ndarray | None = None, blur: float = 0.0) -> np.ndarray:
        rng = self.rng
        z = depth.copy()
        if self.realistic:
            # active stereo: sigma_z = z^2 * d_sigma / (f * B), correlated over the matching window
            k = STEREO_WINDOW
            h, w = z.shape
            coarse = rng.standard_normal((h // k + 1, w // k + 1), dtype=np.float32)
            corr = np.repeat(np.repeat(coarse, k, axis=0), k, axis=1)[:h, :w]
            sig = STEREO_SUBPIXEL / (self.focal * STEREO_BASELINE)
            z += (0.8 * corr + 0.6 * rng.standard_normal(z.shape, dtype=np.float32)) * (np.float32(sig) * z * z)
        else:
            z += rng.standard_normal(z.shape, dtype=np.float32) * (np.float32(0.002) * z * z)
        gy, gx = np.gradient(depth)
        edge = np.flatnonzero(gx * gx + gy * gy > 0.05 ** 2)
        z.flat[edge[rng.random(edge.size, dtype=np.float32) < 0.6]] = 0.0
        if self.dropout > 0:
            n = max(1, int(self.dropout * z.size / 30))
            rows = rng.integers(0, z.shape[0], n)
            cols = rng.integers(0, z.shape[1], n)
            for rr, cc in zip(rows, cols, strict=True):
                z[max(0, rr - 2):rr + 3, max(0, cc - 3):cc + 3] = 0.0
        if img is not None:
            from vaplan.sim.disinfection.door_perception import _dilate

            sat = _channel_max(img) >= SATURATED
            dark = (img[..., 0].astype(np.int16) + img[..., 1] + img[..., 2]) <= 3 * DARK
            if sat.any():
                sat = _dilate(sat)  # scipy.ndimage.binary_dilation's cross, one step
            z[sat | dark] = 0.0
            if blur > 1.0:  # the matcher finds no texture in a smeared image
                z[rng.random(z.shape, dtype=np.float32) < min(0.8, 0.08 * (blur - 1.0))] = 0.0
        z[depth >= 5.9] = 0.0  # beyond the sensor's range
        return z

    def overview(self, *, width: int = 480, height: int = 360, azimuth: float = 135.0,
                 elevation: float = -25.0, distance: float = 2.6) -> np.ndarray:
        """An RGB picture of the whole cell from a free camera looking at the door (docs, console)."""
        mj = self.mujoco
        r = mj.Renderer(self.model, height, width)
        try:
            cam = mj.MjvCamera()
            cam.type = mj.mjtCamera.mjCAMERA_FREE
            x, y, _ = self.base_pose_true
            cam.lookat[:] = [(x + DOOR_X) / 2, 0.5 * (y + self.scene.handle_y), 0.8]
            cam.azimuth, cam.elevation, cam.distance = azimuth, elevation, distance
            r.update_scene(self.data, camera=cam)
            return r.render().copy()
        finally:
            r.close()

    def project(self, p_world, *, true: bool = False) -> tuple[float, float, float]:
        """Image ``(col, row)`` and depth of a world point in the nominal mast camera (pinhole),
        by the odometry (``true``: by the true base pose, the judge's)."""
        b = self.to_base(p_world, true=true)
        xc = b[0] - 0.09
        if xc <= 1e-6:
            return (math.nan, math.nan, xc)
        u = -b[1] / xc
        v = (b[2] - CAMERA_HEIGHT) / xc
        cx, cy = (self.width - 1) / 2, (self.height - 1) / 2
        return (cx + self.focal * u, cy - self.focal * v, xc)

    def unproject(self, col: float, row: float, depth: float) -> np.ndarray:
        """The world point at image ``(col, row)`` and optical-axis ``depth``."""
        cx, cy = (self.width - 1) / 2, (self.height - 1) / 2
        u = (col - cx) / self.focal
        v = (cy - row) / self.focal
        return self.to_world([0.09 + depth, -u * depth, CAMERA_HEIGHT + v * depth])

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
