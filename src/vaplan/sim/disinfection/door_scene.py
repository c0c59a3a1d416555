"""Scene analysis in the disinfection cell: is the handle under glare?

Glare is a context of the cell's task (``skeleton(modes=True)``'s ``contexts: {clear, glare}``): a
trial's scene holds it for every frame (:class:`~vaplan.sim.disinfection.door_world.DoorCell`'s
``glare``: the handle's finish washes out towards white and a share of its pixels return no depth).
The robot tells the two apart from one colour frame at the trial's start, before any module:

- :func:`washed_out_fraction`: the share of the frame's pixels that are near white (the darkest
  channel at least :data:`SATURATED_LEVEL`) but not clipped (no channel above :data:`CLIP_LEVEL`):
  the washed-out finish. Clear scenes have near-white pixels too -- a white door, the white sign,
  clipped specular highlights of the bare lamps on metal -- so the plain saturated fraction
  overlaps between the scenes (median 0.80 % clear, 1.00 % under glare on seeds 0-39; its best cut
  is right on 0.61 of those 80 frames); the glare's wash keeps the finish's tint a few levels short of full
  scale, which separates them;
- :func:`classify_glare`: ``"glare"`` when that share is at least :data:`GLARE_THRESHOLD`, else
  ``"clear"``; the ``classify(observation) -> context name`` of
  :class:`vaplan.runtime.ContextAware`, ``observation`` being the frame's washed-out fraction;
- :func:`calibrate`: the feature on rendered start frames of seeded random layouts, each rendered
  clear and under glare, and the threshold that separates them best (the midpoint of the best cut
  on those frames); :data:`GLARE_THRESHOLD` is its value on the layouts of docs/disinfection_cell.md
  ("Scene analysis"), :func:`accuracy` the classifier's share right on other seeds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SATURATED_LEVEL", "CLIP_LEVEL", "GLARE_THRESHOLD", "GLARE", "washed_out_fraction", "best_threshold",
           "classify_glare", "scene_frames",
           "calibrate", "accuracy", "Calibration"]

#: A pixel is near white when its darkest channel is at least this (0-255).
SATURATED_LEVEL = 215
#: A pixel with a channel above this is a clipped highlight, not a washed-out finish.
CLIP_LEVEL = 250
#: The washed-out share of a frame from which the classifier says ``"glare"`` (:func:`calibrate`
#: on seeds 0-39, docs/disinfection_cell.md "Scene analysis").
GLARE_THRESHOLD = 0.000254
#: The glare of the ``glare`` context: the share of the handle's pixels without depth, its colour
#: washed out (:class:`~vaplan.sim.disinfection.door_world.DoorCell`).
GLARE = 0.6


def washed_out_fraction(rgb: np.ndarray, *, level: int = SATURATED_LEVEL, clip: int = CLIP_LEVEL) -> float:
    """The share of ``rgb``'s pixels whose darkest channel is at least ``level`` and whose brightest
    is at most ``clip``.

    Parameters
    ----------
    rgb : numpy.ndarray
        An ``(H, W, 3)`` uint8 colour image.
    level : int, default :data:`SATURATED_LEVEL`
        The near-white level.
    clip : int, default :data:`CLIP_LEVEL`
        Above it a channel is clipped.

    Returns
    -------
    float
        In [0, 1].

    Examples
    --------
    >>> import numpy as np
    >>> img = np.zeros((10, 10, 3), np.uint8)
    >>> img[:2, :5] = 240
    >>> img[5, :] = 255
    >>> washed_out_fraction(img)
    0.1
    """
    a = np.asarray(rgb)
    if a.ndim != 3 or a.shape[2] < 3 or a.size == 0:
        raise ValueError(f"expected an (H, W, 3) colour image, got shape {a.shape}")
    r, g, b = a[..., 0], a[..., 1], a[..., 2]
    dark = np.minimum(np.minimum(r, g), b)
    bright = np.maximum(np.maximum(r, g), b)
    return float(np.count_nonzero((dark >= level) & (bright <= clip))) / float(dark.size)


def classify_glare(observation, *, threshold: float = GLARE_THRESHOLD) -> str:
    """The scene's context from a start frame's washed-out fraction: ``"glare"`` or ``"clear"``.

    Parameters
    ----------
    observation : float or numpy.ndarray
        The frame's :func:`washed_out_fraction`, or the colour frame itself.
    threshold : float, default :data:`GLARE_THRESHOLD`
        The fraction from which the scene is ``"glare"``.

    Returns
    -------
    str
    """
    x = washed_out_fraction(observation) if isinstance(observation, np.ndarray) else float(observation)
    return "glare" if x >= threshold else "clear"


def scene_frames(seeds, *, glare: float = GLARE, width: int = 320, height: int = 240):
    """Start frames of the random layouts ``seeds``, each clear and under ``glare``: yields
    ``(seed, clear rgb, glare rgb)`` (the robot at its start pose, its arm stowed, the cell's
    realistic camera).

    Parameters
    ----------
    seeds : iterable of int
        Layout seeds (:func:`~vaplan.sim.disinfection.door_world.generate_door_scene`).
    glare : float, default :data:`GLARE`
        The glare context's glare.
    width, height : int
        Camera resolution.
    """
    from vaplan.sim.disinfection.door_world import DoorCell, generate_door_scene

    for s in seeds:
        sc = generate_door_scene(seed=int(s))
        out = []
        for g in (0.0, glare):
            cell = DoorCell(sc, width=width, height=height, seed=int(s), glare=g)
            cell.stow_arm()  # as a trial starts (DoorModules.new_trial)
            try:
                out.append(cell.frame(depth=False).rgb)
            finally:
                cell.close()
        yield int(s), out[0], out[1]


@dataclass(frozen=True)
class Calibration:
    """:func:`calibrate`'s result.

    Attributes
    ----------
    threshold : float
        The chosen threshold (midpoint of the best cut).
    accuracy : float
        The share of the calibration frames it classifies right.
    clear, glare : tuple of float
        The washed-out fractions of the clear and the glare frames.
    """

    threshold: float
    accuracy: float
    clear: tuple[float, ...]
    glare: tuple[float, ...]


def best_threshold(clear, glare) -> tuple[float, float]:
    """The threshold ``t`` (``glare`` when ``x >= t``) right on the most of the two samples, the
    midpoint between neighbouring values (ties: the lowest such cut), and its accuracy.

    Parameters
    ----------
    clear, glare : sequence of float
        The feature on clear and on glare frames.

    Returns
    -------
    tuple of (float, float)
    """
    xs = np.sort(np.unique(np.concatenate([np.asarray(clear, float), np.asarray(glare, float)])))
    cuts = np.concatenate([[xs[0] - 1e-9], (xs[:-1] + xs[1:]) / 2, [xs[-1] + 1e-9]])
    c, g = np.asarray(clear, float), np.asarray(glare, float)
    right = [(np.count_nonzero(c < t) + np.count_nonzero(g >= t)) for t in cuts]
    k = int(np.argmax(right))
    return float(cuts[k]), right[k] / float(len(c) + len(g))


def calibrate(seeds, *, glare: float = GLARE) -> Calibration:
    """The washed-out fraction of every clear and glare start frame of ``seeds``
    (:func:`scene_frames`) and the threshold that separates them best (:func:`best_threshold`).

    Parameters
    ----------
    seeds : iterable of int
        Layout seeds.
    glare : float, default :data:`GLARE`
        The glare context's glare.

    Returns
    -------
    Calibration
    """
    clear, glared = [], []
    for _s, a, b in scene_frames(seeds, glare=glare):
        clear.append(washed_out_fraction(a))
        glared.append(washed_out_fraction(b))
    t, acc = best_threshold(clear, glared)
    return Calibration(t, acc, tuple(clear), tuple(glared))


def accuracy(seeds, *, threshold: float = GLARE_THRESHOLD, glare: float = GLARE) -> float:
    """The share of the clear and glare start frames of ``seeds`` :func:`classify_glare` names right.

    Parameters
    ----------
    seeds : iterable of int
        Layout seeds (not those the threshold was chosen on).
    threshold : float, default :data:`GLARE_THRESHOLD`
    glare : float, default :data:`GLARE`

    Returns
    -------
    float
    """
    right = n = 0
    for _s, a, b in scene_frames(seeds, glare=glare):
        right += classify_glare(a, threshold=threshold) == "clear"
        right += classify_glare(b, threshold=threshold) == "glare"
        n += 2
    return right / n if n else float("nan")
