"""Colour image segmentation of thesis section 4.1.2 (Alg. 4.1-4.4, Fig. 4.3).

Every function is pure: NumPy in, NumPy out. Images are float arrays in [0, 1] unless stated.
Canny runs through OpenCV on 8-bit images, so intermediate float images are mapped to 0..255 and
the thresholds of Alg. 4.2 are grey levels on that scale.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vaplan.errors import InputError, require

__all__ = [
    "ColorSegmentation",
    "localized_gamma",
    "histogram_thresholds",
    "local_complexity_edges",
    "unsharp_edges",
    "color_segmentation",
    "as_float_rgb",
]


def _cv2():
    return require("cv2", "vision")


def as_float_rgb(rgb: np.ndarray, *, source: str = "rgb") -> np.ndarray:
    """Check an ``H x W x 3`` uint8 image and return it as float32 in [0, 1]."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise InputError(f"expected an H x W x 3 image, got shape {rgb.shape}", source=source)
    if rgb.dtype != np.uint8:
        raise InputError(f"expected dtype uint8, got {rgb.dtype}", source=source)
    return rgb.astype(np.float32) / 255.0


def _to_u8(img: np.ndarray) -> np.ndarray:
    return np.clip(img * 255.0 + 0.5, 0, 255).astype(np.uint8)


def _gray(img: np.ndarray) -> np.ndarray:
    if img.ndim == 2:
        return img
    return (0.299 * img[..., 0] + 0.587 * img[..., 1] + 0.114 * img[..., 2]).astype(np.float32)


def localized_gamma(
    image: np.ndarray, *, blur_steps: int = 3, ksize: int = 5, amplitude: float = 1.0
) -> np.ndarray:
    """Localized gamma transform, Alg. 4.1 / Eq. 4.2.

    A grey copy is blurred ``blur_steps`` times with a ``ksize`` box filter (the thesis' "multiple
    blur filters"; it gives no values, these are ours), and each pixel is raised to its own
    exponent ``1 - C_blur`` (the reading of Alg. 4.1; Eq. 4.2 writes the exponent as
    ``K_n(V_in)/n``): ``C_gamma = A * C_image ** (1 - C_blur)``. Bright neighbourhoods get an
    exponent near 0 (flattened), dark ones near 1 (kept), which lifts shadowed boundaries.

    Parameters
    ----------
    image : (H, W, 3) or (H, W) float in [0, 1]
    blur_steps, ksize : the blur recursion depth and aperture.
    amplitude : ``A`` of Eq. 4.1.
    """
    cv2 = _cv2()
    blur = _gray(image).astype(np.float32)
    for _ in range(int(blur_steps)):
        blur = cv2.blur(blur, (ksize, ksize))
    expo = 1.0 - np.clip(blur, 0.0, 1.0)
    if image.ndim == 3:
        expo = expo[..., None]
    # x ** e = exp(e * log x), with log 0 -> a large negative number (0 ** e = 0 for e > 0)
    logx = np.log(np.maximum(image, 1e-6, dtype=np.float32))
    out = amplitude * np.exp(expo * logx)
    return np.clip(out, 0.0, None).astype(np.float32)


def histogram_thresholds(image: np.ndarray) -> tuple[int, int]:
    """Lower and upper Canny thresholds from the intensity histogram, Alg. 4.2.

    The histogram (256 grey levels, all channels) is split about the mean value; each threshold is
    the grey level at which the cumulative count reaches half of its partition, i.e. the medians
    of the lower and upper halves (≈ the quartiles). Alg. 4.2 writes the upper cumulative sum from
    0; we read it from the mean, the only reading that lands in the upper partition.

    Returns
    -------
    (L_thresh, U_thresh) : grey levels in 0..255 with ``L <= U``.
    """
    u8 = _to_u8(np.asarray(image, np.float32))
    hist = np.bincount(u8.ravel(), minlength=256).astype(np.int64)
    levels = np.arange(256)
    total = hist.sum()
    avg = float((hist * levels).sum() / max(total, 1))
    cut = int(np.floor(avg))
    lower, upper = hist[: cut + 1], hist[cut + 1 :]
    cum_l = np.cumsum(lower)
    low = int(np.searchsorted(cum_l, 0.5 * cum_l[-1])) if cum_l[-1] > 0 else cut
    if upper.sum() > 0:
        cum_u = np.cumsum(upper)
        up = cut + 1 + int(np.searchsorted(cum_u, 0.5 * cum_u[-1]))
    else:
        up = cut
    return low, max(low, up)


def _canny(img_u8: np.ndarray, low: float, high: float) -> np.ndarray:
    return _cv2().Canny(img_u8, float(low), float(high), L2gradient=True) > 0


def local_complexity_edges(
    c_gamma: np.ndarray, low: float, high: float, *, window: int = 7
) -> np.ndarray:
    """Processing stage 1, local complexity, Alg. 4.3.

    Canny on the grey ``C_gamma``; a ``window`` x ``window`` uniform kernel turns the edge map into
    a local contour density ``C_comp`` (normalised to [0, 1] by its maximum); each colour channel,
    weighted by that density, is edge-detected again and the three maps are OR-ed. Busy areas
    become finely divided; smooth areas (density 0) produce nothing here.

    Returns
    -------
    (H, W) bool edge map ``C_seg_1``.
    """
    cv2 = _cv2()
    contours = _canny(_to_u8(_gray(c_gamma)), low, high).astype(np.float32)
    comp = cv2.blur(contours, (window, window))
    peak = float(comp.max())
    if peak > 0:
        comp = comp / peak
    out = np.zeros(c_gamma.shape[:2], bool)
    for ch in range(c_gamma.shape[2]):
        out |= _canny(_to_u8(c_gamma[..., ch] * comp), low, high)
    return out


def unsharp_edges(c_gamma: np.ndarray, low: float, high: float, *, ksize: int = 5) -> np.ndarray:
    """Processing stage 2, pseudo-unsharp mask, Alg. 4.4.

    ``scale = L/U``; ``C_filter = C_gamma - scale * blur(C_gamma)``; ``C_unsharp = C_filter *
    C_gamma``; Canny per colour channel, OR-ed. Amplifies the faint gradients of smooth areas.

    Returns
    -------
    (H, W) bool edge map ``C_seg_2``.
    """
    cv2 = _cv2()
    scale = float(low) / float(high) if high > 0 else 0.0
    blur = cv2.blur(c_gamma, (ksize, ksize))
    unsharp = (c_gamma - scale * blur) * c_gamma
    out = np.zeros(c_gamma.shape[:2], bool)
    for ch in range(c_gamma.shape[2]):
        out |= _canny(_to_u8(unsharp[..., ch]), low, high)
    return out


@dataclass(frozen=True)
class ColorSegmentation:
    """Result of the colour pipeline (Fig. 4.3): both stage edge maps, their OR, the patches."""

    stage1: np.ndarray
    stage2: np.ndarray
    edges: np.ndarray
    labels: np.ndarray  # int32, 0 = edge pixel, 1..n = patch
    n_patches: int
    thresholds: tuple[int, int]


def color_segmentation(
    rgb: np.ndarray,
    *,
    blur_steps: int = 3,
    gamma_ksize: int = 5,
    complexity_window: int = 7,
    unsharp_ksize: int = 5,
) -> ColorSegmentation:
    """Full colour segmentation, Alg. 4.1 -> 4.2 -> (4.3 OR 4.4), then patch labelling.

    The OR of the two stages' edge maps is ``C_seg``; its non-edge areas, labelled 4-connected (so a
    thin 8-connected edge line closes a region), are the colour patches.

    Parameters
    ----------
    rgb : (H, W, 3) uint8
    """
    cv2 = _cv2()
    img = as_float_rgb(rgb)
    c_gamma = localized_gamma(img, blur_steps=blur_steps, ksize=gamma_ksize)
    low, high = histogram_thresholds(c_gamma)
    s1 = local_complexity_edges(c_gamma, low, high, window=complexity_window)
    s2 = unsharp_edges(c_gamma, low, high, ksize=unsharp_ksize)
    edges = s1 | s2
    n, labels = cv2.connectedComponents((~edges).astype(np.uint8), connectivity=4, ltype=cv2.CV_32S)
    return ColorSegmentation(s1, s2, edges, labels, int(n - 1), (low, high))
