"""Coverage of the handle: the conic-prism spray trajectory (section 4.1.6) and the dose map.

**Trajectory.** Section 4.1.6 restricts the tool to "a conic prism region surrounding the target"
(Fig. 4.8 is missing). Our reading: the nozzle moves on a closed loop that surrounds the handle's
extent in the door-parallel plane, at a stand-off ``s`` in front of the handle, always pointing at
the nearest point of the handle's axis (so the spray directions form a cone around a point-like
knob and a prism of cones around an elongated lever or pull bar). The coverage *model* chosen by
P5 (tracking-mode selection) fixes the loop's shape: ``lever`` (axis horizontal), ``bar`` (axis
vertical) or ``knob`` (no axis: a circle); a wrong model leaves part of the handle unsprayed.
:func:`coverage_path` is pure (positions and aim points in the world), so it is tested on its own.

**Dose.** :class:`DoseMap` samples the grip's surface (the lever, knob or bar geom; not the
rose on the door) at about 1 cm spacing, with outward normals, leaving out the points that face
the door (normal within 80 deg of the door's normal: the room side is what people touch). While spraying, a
point receives dose ``dt`` per control period when it is inside the spray cone (half angle
:data:`CONE_HALF_ANGLE`), within :data:`SPRAY_RANGE` of the nozzle, facing it, and not occluded --
a ray cast from the nozzle (``mj_multiRay``) must hit this point's geom first. A point is covered
once its dose reaches :data:`DOSE_S`; :meth:`DoseMap.coverage` is the covered fraction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "CONE_HALF_ANGLE",
    "SPRAY_RANGE",
    "DOSE_S",
    "COVERAGE_THRESHOLD",
    "COVERAGE_MODELS",
    "coverage_path",
    "DoseMap",
]

CONE_HALF_ANGLE = math.radians(25.0)
SPRAY_RANGE = (0.03, 0.30)
#: Seconds of spray a point needs.
DOSE_S = 0.10
#: A P7 execution succeeds when at least this fraction of the grip is covered.
COVERAGE_THRESHOLD = 0.90
COVERAGE_MODELS = ("lever", "knob", "bar")


def coverage_path(center, half_extent, model: str, *, standoff: float = 0.10, margin: float = 0.03,
                  points: int = 36) -> tuple[np.ndarray, np.ndarray]:
    """The conic-prism loops around a handle: ``(positions, aims)``, each ``(2 points + 3, 3)``.

    Parameters
    ----------
    center : (3,) world point of the handle's grip centre (its front face is ``center[0]``).
    half_extent : (3,) half sizes of the grip along world x (depth), y (width), z (height).
    model : ``"lever"`` | ``"knob"`` | ``"bar"``: the coverage model P5 selected.
    standoff : distance of the loop in front of the grip's front face.
    margin : how far the loop passes outside the grip's extent.

    Examples
    --------
    >>> import numpy as np
    >>> from vaplan.sim.disinfection.coverage import coverage_path
    >>> pos, aim = coverage_path([2.5, 0.0, 1.0], [0.012, 0.07, 0.012], "lever", points=8)
    >>> pos.shape, bool(np.all(pos[:, 0] < 2.5))
    ((19, 3), True)
    """
    if model not in COVERAGE_MODELS:
        from vaplan.errors import InputError

        raise InputError(f"unknown coverage model {model!r}; expected one of {', '.join(COVERAGE_MODELS)}",
                         place="model")
    c = np.asarray(center, float)
    h = np.abs(np.asarray(half_extent, float))
    if model == "lever":
        ay, az = h[1] + margin, 0.6 * (h[2] + margin) + 0.02
        axis = np.array([0.0, max(h[1] - h[2], 0.0), 0.0])
    elif model == "bar":
        ay, az = 0.6 * (h[1] + margin) + 0.02, h[2] + margin
        axis = np.array([0.0, 0.0, max(h[2] - h[1], 0.0)])
    else:
        r = max(h[1], h[2]) + margin
        ay = az = r
        axis = np.zeros(3)
    t = np.linspace(0.0, 2 * math.pi, points + 1)
    # loop 1 in front of the grip (its front and rims); loop 2 wider and nearer the door, tilted
    # inwards (the grip's sides): the two rings of the conic prism
    rings = []
    for depth, grow in ((c[0] - h[0] - standoff, 0.0), (c[0] - h[0] - 0.06, 0.09)):
        rings.append(np.stack([np.full_like(t, depth), c[1] + (ay + grow) * np.cos(t),
                               c[2] + (az + grow) * np.sin(t)], axis=1))
    # between the rings: out to the wider ring first, then in towards the door (never across
    # the grip)
    step = rings[1][:1].copy()
    step[0, 0] = rings[0][-1, 0]
    rings.insert(1, step)
    pos = np.concatenate(rings)
    # aim at the nearest point of the grip's axis segment (the apex line of the cones)
    rel = pos[:, 1:] - c[1:]
    L = axis[1:]
    LL = float(L @ L)
    s = np.clip(rel @ L / LL, -1.0, 1.0) if LL > 0 else np.zeros(len(pos))
    aims = c[None, :] + s[:, None] * axis[None, :]
    return pos, aims


@dataclass
class DoseMap:
    """Sample points of the grip's surface and the dose each received (see the module docstring)."""

    points: np.ndarray  # (n, 3) world
    normals: np.ndarray  # (n, 3)
    geoms: np.ndarray  # (n,) geom id of each point
    dose: np.ndarray  # (n,) seconds

    @classmethod
    def for_cell(cls, cell, spacing: float = 0.01) -> DoseMap:
        m, d = cell.model, cell.data
        mj = cell.mujoco
        mj.mj_forward(m, d)
        pts, nrm, gid = [], [], []
        for g in sorted(cell.handle_geoms):
            name = cell._names[g]
            if name in ("handle_rose", "handle_stem", "handle_posta", "handle_postb"):
                continue
            P, N = _surface(int(m.geom_type[g]), m.geom_size[g], spacing, mj)
            R = d.geom_xmat[g].reshape(3, 3)
            pts.append(P @ R.T + d.geom_xpos[g])
            nrm.append(N @ R.T)
            gid.append(np.full(len(P), g))
        P, N, G = np.concatenate(pts), np.concatenate(nrm), np.concatenate(gid)
        keep = N[:, 0] < math.cos(math.radians(80.0))  # the room side: not facing the door (+x)
        return cls(P[keep], N[keep], G[keep].astype(np.int32), np.zeros(int(keep.sum())))

    def exposed(self, cell) -> np.ndarray:
        """Which points the spray reaches from the nozzle's current pose (boolean mask)."""
        p0 = cell.nozzle_true
        a = cell.nozzle_axis_true
        w = self.points - p0
        dist = np.linalg.norm(w, axis=1)
        u = w / np.maximum(dist, 1e-9)[:, None]
        ok = (dist >= SPRAY_RANGE[0]) & (dist <= SPRAY_RANGE[1])
        ok &= u @ a >= math.cos(CONE_HALF_ANGLE)
        ok &= np.einsum("ij,ij->i", self.normals, -u) > 0.0
        idx = np.flatnonzero(ok)
        if len(idx) == 0:
            return ok
        mj = cell.mujoco
        geomid = np.full(len(idx), -1, np.int32)
        hit = np.zeros(len(idx))
        tool = mj.mj_name2id(cell.model, mj.mjtObj.mjOBJ_BODY, "tool")
        mj.mj_multiRay(cell.model, cell.data, p0, np.ascontiguousarray(u[idx]).ravel(), None, 1, tool,
                       geomid, hit, None, len(idx), SPRAY_RANGE[1] + 0.05)
        visible = (geomid == self.geoms[idx]) & (np.abs(hit - dist[idx]) < 0.006)
        ok[idx] = visible
        return ok

    def expose(self, cell, dt: float) -> None:
        self.dose[self.exposed(cell)] += dt

    def reset(self) -> None:
        self.dose[:] = 0.0

    def coverage(self) -> float:
        """Fraction of the sampled grip surface that received :data:`DOSE_S`."""
        return float(np.mean(self.dose >= DOSE_S)) if len(self.dose) else 0.0


def _surface(kind: int, size, spacing: float, mj) -> tuple[np.ndarray, np.ndarray]:
    """Points and outward normals on a geom's surface in its own frame."""
    T = mj.mjtGeom
    if kind == int(T.mjGEOM_SPHERE):
        r = float(size[0])
        n = max(40, int(4 * math.pi * r * r / spacing**2))
        k = np.arange(n) + 0.5
        phi = np.arccos(1 - 2 * k / n)
        th = math.pi * (1 + 5**0.5) * k
        N = np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], axis=1)
        return r * N, N
    if kind == int(T.mjGEOM_CAPSULE):
        r, hl = float(size[0]), float(size[1])
        na = max(12, int(2 * math.pi * r / spacing) + 1)
        nz = max(2, int(2 * hl / spacing) + 1)
        a = np.linspace(0, 2 * math.pi, na, endpoint=False)
        z = np.linspace(-hl, hl, nz)
        A, Z = np.meshgrid(a, z)
        N = np.stack([np.cos(A).ravel(), np.sin(A).ravel(), np.zeros(A.size)], axis=1)
        P = r * N + np.stack([np.zeros(A.size), np.zeros(A.size), Z.ravel()], axis=1)
        caps_P, caps_N = [], []
        m = max(12, int(2 * math.pi * r * r / spacing**2))
        k = np.arange(m) + 0.5
        phi = np.arccos(1 - k / m)  # a hemisphere
        th = math.pi * (1 + 5**0.5) * k
        H = np.stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)], axis=1)
        for sign in (1.0, -1.0):
            Hn = H * np.array([1.0, 1.0, sign])
            caps_P.append(r * Hn + np.array([0.0, 0.0, sign * hl]))
            caps_N.append(Hn)
        return np.concatenate([P, *caps_P]), np.concatenate([N, *caps_N])
    # cylinders and anything else: the side only
    r, hl = float(size[0]), float(size[1])
    na = max(12, int(2 * math.pi * r / spacing) + 1)
    a = np.linspace(0, 2 * math.pi, na, endpoint=False)
    z = np.linspace(-hl, hl, max(2, int(2 * hl / spacing) + 1))
    A, Z = np.meshgrid(a, z)
    N = np.stack([np.cos(A).ravel(), np.sin(A).ravel(), np.zeros(A.size)], axis=1)
    return r * N + np.stack([np.zeros(A.size), np.zeros(A.size), Z.ravel()], axis=1), N
