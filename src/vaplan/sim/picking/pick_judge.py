"""Outcome detection from the simulator (the experimenter's eye, never seen by the modules' logic).

After each module (section 6.2; Ch. 2's failure definition):

- **collision**: a robot geom (a finger or the palm) touched the table, or touched an object
  other than the one being picked and moved it more than 1 cm, during the module;
- **target lost from view**: the picked object's centre projects outside the wrist camera image
  after an approach subtask (P1, P2, P4);
- **wrong object**: the selected region is not (mostly) one target item (P3 / a track taken after a
  manual P1), or it is not the *specified* item (``state.wanted``), or another object than the
  target came up (P5);
- **tracking lost** (counted as "target lost from view"): after P1, P2 or P4 the robot's track has
  left the target: its estimate lies more than :data:`TRACK_SLIP` from the target and nearer
  another object (the tracker followed a neighbour or a reflection);
- **failed grasp**: after P5 the target did not rise 5 cm; **drop**: it rose but is no longer held;
- **success** (P5): the target is more than 5 cm above where it lay and touches a finger after the
  0.5 s hold.

Soft errors (operator re-attempts) are decided by the operator model, not here.
"""

from __future__ import annotations

import math

import numpy as np

from vaplan.sim.scenes import object_extents, short_axis

__all__ = ["check", "object_of_region", "world_grasp_angle", "object_top", "LIFT", "FAULTS"]

#: Rise (metres) that counts as lifted.
LIFT = 0.05
#: A non-target touched and moved more than this (metres) is a collision.
DISPLACED = 0.01
#: A robot's track this far (metres) from its target and nearer another object has left the target.
TRACK_SLIP = 0.02
FAULTS = ("collision with the table", "collision with a non-target", "target lost from view",
          "wrong object selected", "wrong object", "failed grasp", "drop")


def object_of_region(frame, mask: np.ndarray, *, purity: float = 0.6, coverage: float = 0.4) -> int | None:
    """The object a detected region is, from the ground-truth segmentation: the majority object if it
    makes up ``purity`` of the region and the region covers ``coverage`` of its visible pixels."""
    seg = frame.segmentation
    if seg.size == 0 or not mask.any():
        return None
    ids = seg[mask]
    ids = ids[ids >= 0]
    if ids.size == 0:
        return None
    vals, counts = np.unique(ids, return_counts=True)
    k = int(np.argmax(counts))
    obj = int(vals[k])
    if counts[k] < purity * mask.sum():
        return None
    if counts[k] < coverage * (seg == obj).sum():
        return None
    return obj


def world_grasp_angle(obj, rot: np.ndarray) -> float | None:
    """World angle of the direction the fingers must close along (the short horizontal side), or
    ``None`` for a round or tilted top view."""
    d = short_axis(obj, rot)
    if d is None:
        return None
    a = (math.atan2(d[1], d[0]) + math.pi / 2) % math.pi - math.pi / 2
    return math.pi / 2 if a <= -math.pi / 2 + 1e-12 else a


def object_top(cell, i: int) -> float:
    """World z of the top of object ``i``."""
    o = cell.scene.objects[i]
    R = cell.object_yaw_axes(i)
    ext = object_extents(o)
    return float(cell.object_position(i)[2] + np.abs(R[2, :]) @ ext)


def check(state, subtask: str) -> str | None:
    """The hard fault the module just caused, or ``None``."""
    c = state.cell
    for idx, kind in c.collisions:
        if kind == "table":
            return "collision with the table"
        if idx != state.target and displaced(c, idx):
            return "collision with a non-target"
    t = state.target
    if t is not None and state.wanted is not None and t != state.wanted:
        return "wrong object selected"
    if subtask in ("P1", "P2", "P4") and t is not None:
        col, row, _ = c.project(c.object_position(t), true_camera=True)
        if not (math.isfinite(col) and 0 <= col < c.width and 0 <= row < c.height):
            return "target lost from view"
        if state.estimate is not None and track_left(c, t, state.estimate.xy):
            return "target lost from view"
    if subtask == "P5":
        if t is None:
            return "failed grasp"
        rise = c.object_position(t)[2] - c.initial_z[t]
        held = bool(c.contacts_with(t))
        if rise > LIFT and held:
            return None
        for j in range(len(c.scene.objects)):
            if j != t and c.object_position(j)[2] - c.initial_z[j] > LIFT:
                return "wrong object"
        return "drop" if rise > 0.02 else "failed grasp"
    return None


def track_left(cell, t: int, xy) -> bool:
    """The robot's estimate ``xy`` of target ``t`` lies more than :data:`TRACK_SLIP` from it and
    nearer another object's centre."""
    d = [float(np.hypot(*(cell.object_position(i)[:2] - xy))) for i in range(len(cell.scene.objects))]
    return d[t] > TRACK_SLIP and min(d) < d[t]


def displaced(cell, i: int, tol: float = DISPLACED) -> bool:
    """Object ``i`` has been pushed more than ``tol`` metres from where it lay."""
    p = cell.object_position(i)
    return bool(np.hypot(*(p[:2] - cell.initial_xy[i])) > tol or p[2] - cell.initial_z[i] > tol)


def bad_contact(state) -> bool:
    """True once the robot has touched the table or pushed a non-target (the module stops)."""
    c = state.cell
    return any(kind == "table" or (idx != state.target and displaced(c, idx)) for idx, kind in c.collisions)
