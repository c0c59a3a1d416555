"""The work surface from a depth image: a robust plane fit, its tilt, and heights above it.

For a pinhole camera a plane ``n . X = d`` (unit normal ``n`` in camera coordinates: x right,
y down, z along the optical axis; ``d`` the perpendicular distance) has *inverse* depth affine in
the pixel coordinates::

    1 / Z(u, v) = a (u - cx) + b (v - cy) + c,   a = n_x / (f d),  b = n_y / (f d),  c = n_z / d

so the plane is fitted without the intrinsics, by RANSAC on ``1 / Z`` over a grid sample of the
valid pixels (a residual counts in depth, ``|Z - Z_plane| ~ Z^2 |1/Z - 1/Z_plane|``), refined by
least squares on the inliers. Only the *tilt* needs the focal length ``f``:
``tan(tilt) = f sqrt(a^2 + b^2) / c``; the distance along the optical axis at the image centre is
``1 / c``, the perpendicular one ``cos(tilt) / c``, and a point of depth ``Z`` stands
``d (1 - Z / Z_plane)`` above the plane.

Invalid readings (0, negative, NaN, +/-inf) are left out of the fit and get a NaN height; they are
never replaced by a value.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from vaplan.errors import InputError

__all__ = ["PlaneFit", "fit_plane", "height_map", "valid_depth", "DEFAULT_FOVY_DEG"]

#: Vertical field of view assumed when no focal length is given (a RealSense D435's colour
#: stream, and the simulated cameras), degrees. Only the reported tilt depends on it.
DEFAULT_FOVY_DEG = 58.0


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Boolean mask of the readings: finite and > 0."""
    with np.errstate(invalid="ignore"):
        return np.isfinite(depth) & (depth > 0)


@dataclass(frozen=True)
class PlaneFit:
    """A fitted work surface.

    Attributes
    ----------
    coefficients : (a, b, c) of ``1/Z = a (u - cx) + b (v - cy) + c`` (image-centred pixels).
    distance : camera to surface along the optical axis (at the image centre), depth units.
    normal_distance : perpendicular camera-surface distance, depth units.
    tilt : angle between the optical axis and the surface normal, radians.
    tilt_direction : image direction (radians, ``atan2(dy, dx)``, y down) in which the surface
        comes nearer the camera.
    inlier_fraction : share of the sampled valid pixels within the threshold of the plane.
    method : ``"ransac"`` or ``"histogram"``.
    """

    coefficients: tuple[float, float, float]
    distance: float
    normal_distance: float
    tilt: float
    tilt_direction: float
    inlier_fraction: float
    shape: tuple[int, int]
    method: str = "ransac"

    def plane_depth(self) -> np.ndarray:
        """Depth of the fitted surface at every pixel (``inf`` where it is behind the camera)."""
        h, w = self.shape
        a, b, c = self.coefficients
        u = np.arange(w, dtype=np.float32) - (w - 1) / 2
        v = np.arange(h, dtype=np.float32) - (h - 1) / 2
        inv = (a * u)[None, :] + (b * v)[:, None] + np.float32(c)
        with np.errstate(divide="ignore"):
            return np.where(inv > 0, 1.0 / inv, np.inf).astype(np.float32)


def _focal(shape: tuple[int, int], focal: float | None, fovy_deg: float) -> float:
    if focal is not None:
        return float(focal)
    return 0.5 * shape[0] / math.tan(math.radians(fovy_deg) / 2)


def _solve(u: np.ndarray, v: np.ndarray, w: np.ndarray) -> np.ndarray | None:
    A = np.c_[u, v, np.ones_like(u)]
    try:
        sol, *_ = np.linalg.lstsq(A, w, rcond=None)
    except np.linalg.LinAlgError:
        return None
    return sol


def fit_plane(
    depth: np.ndarray,
    *,
    threshold: float | None = None,
    hypotheses: int = 64,
    sample: int = 2500,
    focal: float | None = None,
    fovy_deg: float = DEFAULT_FOVY_DEG,
    seed: int = 0,
) -> PlaneFit:
    """Fit the work surface to a depth image by RANSAC on inverse depth (module docstring).

    Parameters
    ----------
    depth : (H, W) array, depth along the optical axis; invalid readings allowed anywhere.
    threshold : inlier distance in depth units (default 4 mm: 0.004 for float depth, 4 for
        integer millimetres), widened with the square of the depth beyond 0.5 m (metres).
    hypotheses : random triples tried.
    sample : about this many valid pixels (a regular grid) take part.
    focal, fovy_deg : the focal length in pixels, or the vertical field of view it follows from
        (only the tilt uses it).
    seed : the RANSAC stream; the fit is deterministic for a given image.

    Returns
    -------
    PlaneFit
        The plane with the most inliers (the work surface is the largest plane in a bin-picking
        view), refined by least squares.

    Raises
    ------
    InputError
        If the image has fewer than 3 valid readings.

    Examples
    --------
    >>> import math, numpy as np
    >>> d = np.full((120, 160), 0.6, np.float32); d[40:60, 50:90] = 0.55; d[0, :40] = np.nan
    >>> p = fit_plane(d)
    >>> round(p.distance, 4), round(math.degrees(p.tilt), 2)
    (0.6, 0.0)
    """
    raw = np.asarray(depth)
    if raw.ndim != 2:
        raise InputError(f"expected an H x W depth image, got shape {raw.shape}", source="depth")
    integer = np.issubdtype(raw.dtype, np.integer)
    if threshold is None:
        threshold = 4.0 if integer else 0.004
    d = raw.astype(np.float32, copy=False)
    h, w = d.shape
    u, v, z = _grid_sample(d, sample)
    inv = 1.0 / z
    ref = 500.0 if integer else 0.5  # depth noise grows with Z^2 beyond 0.5 m
    tol = threshold * np.maximum(1.0, (z / ref) ** 2)
    tol_inv = tol / (z * z)
    best = _ransac(u, v, inv, tol_inv, hypotheses=hypotheses, rng=np.random.default_rng(seed), area=w * h)
    coef, best = _refine(u, v, inv, tol_inv, best)
    if coef is None or coef[2] <= 0:
        raise InputError("no plane found in the depth image", source="depth")
    a, b, c = (float(x) for x in coef)
    f = _focal((h, w), focal, fovy_deg)
    tilt = math.atan(f * math.hypot(a, b) / c)
    return PlaneFit(
        coefficients=(a, b, c),
        distance=1.0 / c,
        normal_distance=math.cos(tilt) / c,
        tilt=tilt,
        tilt_direction=math.atan2(b, a),
        inlier_fraction=float(best.mean()),
        shape=(h, w),
        method="ransac",
    )


def _grid_sample(d: np.ndarray, sample: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """About ``sample`` valid readings of ``d`` on a regular grid: their pixel coordinates from the
    image centre (``u`` right, ``v`` down) and depths ``z``."""
    h, w = d.shape
    ok = valid_depth(d)
    n_ok = int(ok.sum())
    if n_ok < 3:
        raise InputError("no valid depth reading (all non-finite or <= 0)", source="depth")
    step = max(1, int(math.sqrt(n_ok / sample)))
    rows, cols = np.nonzero(ok[::step, ::step])
    rows, cols = rows * step, cols * step
    z = d[rows, cols].astype(np.float64)
    return cols - (w - 1) / 2.0, rows - (h - 1) / 2.0, z


def _ransac(u: np.ndarray, v: np.ndarray, inv: np.ndarray, tol_inv: np.ndarray, *, hypotheses: int,
            rng: np.random.Generator, area: int) -> np.ndarray:
    """The inliers of the best of ``hypotheses`` planes through random triples (inverse depth
    ``inv`` affine in ``u, v``; nearly collinear triples skipped); all points when no plane has
    3 inliers."""
    n = inv.size
    best = None
    if n >= 3:
        idx = rng.integers(0, n, size=(hypotheses, 3))
        A = np.stack([u[idx], v[idx], np.ones_like(u[idx])], axis=-1)  # (k, 3, 3)
        det = np.linalg.det(A)
        good = np.abs(det) > 1e-6 * area
        if good.any():
            coefs = np.linalg.solve(A[good], inv[idx[good]][..., None])[..., 0]  # (k', 3)
            pred = coefs[:, 0:1] * u[None] + coefs[:, 1:2] * v[None] + coefs[:, 2:3]
            inl = np.abs(pred - inv[None]) < tol_inv[None]
            counts = inl.sum(axis=1)
            k = int(np.argmax(counts))
            best = inl[k]
    if best is None or best.sum() < 3:
        best = np.ones(n, bool)
    return best


def _refine(u: np.ndarray, v: np.ndarray, inv: np.ndarray, tol_inv: np.ndarray,
            best: np.ndarray) -> tuple[np.ndarray | None, np.ndarray]:
    """Least squares on the inliers, re-selecting them, up to three times (until they settle):
    the coefficients ``(a, b, c)`` (None if no solve succeeded) and the final inliers."""
    coef = None
    for _ in range(3):
        sol = _solve(u[best], v[best], inv[best])
        if sol is None:
            break
        coef = sol
        nb = np.abs(coef[0] * u + coef[1] * v + coef[2] - inv) < tol_inv
        if nb.sum() < 3 or np.array_equal(nb, best):
            break
        best = nb
    return coef, best


def height_map(depth: np.ndarray, plane: PlaneFit) -> np.ndarray:
    """Height of every pixel above the fitted surface.

    ``h = d (1 - Z / Z_plane)`` with ``d`` the perpendicular distance: positive above the surface.

    Parameters
    ----------
    depth : numpy.ndarray
        The depth image (depth units; 0 or NaN: no reading).
    plane : PlaneFit
        The fitted work surface (:func:`fit_plane`).

    Returns
    -------
    numpy.ndarray
        float32 heights in depth units, the shape of ``depth`` (NaN: no reading).
    """
    d = np.asarray(depth, np.float32)
    if d.shape != tuple(plane.shape):
        raise InputError(f"depth is {d.shape} but the plane was fitted on {plane.shape}", source="depth")
    h, w = d.shape
    a, b, c = plane.coefficients
    dn = np.float32(plane.normal_distance)
    u = (np.arange(w, dtype=np.float32) - np.float32((w - 1) / 2)) * np.float32(a * plane.normal_distance)
    v = (np.arange(h, dtype=np.float32) - np.float32((h - 1) / 2)) * np.float32(b * plane.normal_distance)
    # d * (1 - Z / Z_plane) = d - Z * d * (1 / Z_plane); 1 / Z_plane is affine in (u, v)
    inv_d = v[:, None] + u[None, :]
    inv_d += np.float32(c * plane.normal_distance)
    with np.errstate(invalid="ignore"):
        out = dn - d * inv_d
        out[~valid_depth(d)] = np.nan
    return out
