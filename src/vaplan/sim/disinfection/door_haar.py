"""A boosted cascade of Haar-like features (Viola-Jones) for the door handle: the thesis' P1
method (section 4.1.7, "a Haar cascade classifier to perform single-item target tracking"), in
numpy (the OpenCV wheels ship no cascade trainer; OpenCV 5 has no ``CascadeClassifier``).

- :func:`integral`: the integral image (a zero row and column in front), so any rectangle's
  sum is four look-ups.
- :func:`haar_features`: two-, three- and four-rectangle features on a :data:`WINDOW` square
  window (every position and size on a 2-pixel grid).
- :class:`Cascade`: stages of discrete AdaBoost decision stumps, each stage's threshold set so
  that it keeps :attr:`Cascade.min_detection` of the positives; :meth:`Cascade.detect` scans a
  grey image over positions and a scale pyramid with variance-normalised windows and returns the
  boxes every stage accepted, strongest first.
- :func:`train_cascade`: trains on positive and negative windows, the negatives of each stage
  the previous stages' false positives (bootstrapping).
- :func:`rendered_windows`: training windows from rendered frames of the disinfection cell's
  random layouts (the handle's box from the renderer's segmentation: labelling, not the robot's
  knowledge); :func:`load_cascade` / :meth:`Cascade.to_json` store a trained cascade.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field

import numpy as np

from vaplan.errors import InputError

__all__ = ["WINDOW", "integral", "haar_features", "Cascade", "train_cascade", "rendered_windows", "load_cascade",
           "CASCADE_PATH", "grey"]

#: The detector's window side, pixels.
WINDOW = 20
#: Where the trained handle cascade lives (``python -m vaplan.sim.disinfection.door_haar`` writes it).
CASCADE_PATH = os.path.join(os.path.dirname(__file__), "handle_cascade.json")


def grey(rgb: np.ndarray) -> np.ndarray:
    """Luminance (float64) of an RGB image."""
    f = np.asarray(rgb, dtype=np.float64)
    return f[..., 0] * 0.299 + f[..., 1] * 0.587 + f[..., 2] * 0.114


def integral(img: np.ndarray) -> np.ndarray:
    """The integral image with a leading zero row and column: ``ii[r, c]`` is the sum of
    ``img[:r, :c]`` (a stack of images: over the last two axes)."""
    a = np.asarray(img, dtype=np.float64)
    ii = np.zeros(a.shape[:-2] + (a.shape[-2] + 1, a.shape[-1] + 1))
    ii[..., 1:, 1:] = a.cumsum(-2).cumsum(-1)
    return ii


def haar_features(window: int = WINDOW, step: int = 2) -> np.ndarray:
    """Haar-like features as rows of up to four weighted rectangles ``(r, c, h, w, weight)``
    (shape (F, 4, 5); unused rectangles have weight 0): horizontal and vertical two- and
    three-rectangle features and the four-rectangle (diagonal) feature."""
    out = []
    for h in range(2, window + 1, step):
        for w in range(2, window + 1, step):
            for r in range(0, window - h + 1, step):
                for c in range(0, window - w + 1, step):
                    if w % 2 == 0:  # left - right
                        out.append([(r, c, h, w // 2, 1), (r, c + w // 2, h, w // 2, -1)])
                    if h % 2 == 0:  # top - bottom
                        out.append([(r, c, h // 2, w, 1), (r + h // 2, c, h // 2, w, -1)])
                    if w % 3 == 0:  # the middle third against the outer ones
                        t = w // 3
                        out.append([(r, c, h, w, 1), (r, c + t, h, t, -3)])
                    if h % 3 == 0:
                        t = h // 3
                        out.append([(r, c, h, w, 1), (r + t, c, t, w, -3)])
                    if w % 2 == 0 and h % 2 == 0:
                        hh, hw = h // 2, w // 2
                        out.append([(r, c, hh, hw, 1), (r, c + hw, hh, hw, -1), (r + hh, c, hh, hw, -1),
                                    (r + hh, c + hw, hh, hw, 1)])
    arr = np.zeros((len(out), 4, 5))
    for i, rects in enumerate(out):
        arr[i, :len(rects)] = rects
    return arr


def _rect_sums(ii: np.ndarray, r0: np.ndarray, c0: np.ndarray, rect) -> np.ndarray:
    """Sums of one rectangle ``(r, c, h, w)`` relative to windows at ``(r0, c0)`` of an integral
    image ``ii`` (2-D), or, with ``ii`` a stack (N, W+1, W+1) and r0 = c0 = 0, of every window."""
    r, c, h, w = (int(v) for v in rect[:4])
    if ii.ndim == 3:
        return ii[:, r + h, c + w] - ii[:, r, c + w] - ii[:, r + h, c] + ii[:, r, c]
    return ii[r0 + r + h, c0 + c + w] - ii[r0 + r, c0 + c + w] - ii[r0 + r + h, c0 + c] + ii[r0 + r, c0 + c]


def _normalise(windows: np.ndarray) -> np.ndarray:
    """Windows with zero mean and unit deviation (the detector's lighting invariance)."""
    w = np.asarray(windows, dtype=np.float64)
    m = w.mean(axis=(1, 2), keepdims=True)
    s = w.std(axis=(1, 2), keepdims=True)
    return (w - m) / np.maximum(s, 1.0)


def _feature_values(ii: np.ndarray, feats: np.ndarray) -> np.ndarray:
    """Feature values (N, F) of a stack of window integral images."""
    out = np.zeros((ii.shape[0], len(feats)))
    for j, f in enumerate(feats):
        for rect in f:
            if rect[4] != 0:
                out[:, j] += rect[4] * _rect_sums(ii, None, None, rect)
    return out


@dataclass
class Stump:
    feature: np.ndarray  # (4, 5) rectangles
    threshold: float
    polarity: int
    alpha: float


@dataclass
class Cascade:
    """Stages of weighted stumps; a window passes a stage when its stumps' vote reaches the
    stage's threshold."""

    stages: list[tuple[list[Stump], float]] = field(default_factory=list)
    window: int = WINDOW
    min_detection: float = 0.995

    def score_windows(self, windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For windows (N, W, W): whether every stage accepts each, and the sum of the stages'
        vote margins (the strength of a detection)."""
        ii = integral(_normalise(windows))
        alive = np.ones(len(windows), bool)
        margin = np.zeros(len(windows))
        for stumps, thr in self.stages:
            vote = np.zeros(len(windows))
            for s in stumps:
                v = np.zeros(len(windows))
                for rect in s.feature:
                    if rect[4] != 0:
                        v += rect[4] * _rect_sums(ii, None, None, rect)
                vote += s.alpha * (s.polarity * v < s.polarity * s.threshold)
            alive &= vote >= thr
            margin = margin + (vote - thr)
        return alive, margin

    def detect(self, image: np.ndarray, *, scale: float = 1.25, stride: int = 2, min_size: int = WINDOW,
               max_size: int | None = None) -> list[tuple[float, tuple[int, int, int, int]]]:
        """Boxes ``(margin, (c0, r0, c1, r1))`` in a grey image whose window every stage
        accepted, over positions (``stride``) and window sizes from ``min_size`` growing by
        ``scale``; overlapping boxes merged (the strongest kept), strongest first."""
        from scipy import ndimage

        img = np.asarray(image, dtype=np.float64)
        H, W = img.shape
        max_size = max_size or min(H, W)
        found = []
        size = float(min_size)
        while size <= max_size:
            k = self.window / size
            small = ndimage.zoom(img, k, order=1) if k != 1 else img
            h, w = small.shape
            if h < self.window or w < self.window:
                break
            rr, cc = np.mgrid[0:h - self.window + 1:stride, 0:w - self.window + 1:stride]
            rr, cc = rr.ravel(), cc.ravel()
            view = np.lib.stride_tricks.sliding_window_view(small, (self.window, self.window))
            wins = view[rr, cc]
            ok, margin = self.score_windows(wins)
            for i in np.nonzero(ok)[0]:
                c0, r0 = cc[i] / k, rr[i] / k
                found.append((float(margin[i]), (int(c0), int(r0), int(c0 + size), int(r0 + size))))
            size *= scale
        found.sort(key=lambda t: -t[0])
        merged: list[tuple[float, tuple[int, int, int, int]]] = []
        for m, b in found:
            if all(_iou(b, b2) < 0.3 for _, b2 in merged):
                merged.append((m, b))
        return merged

    def to_json(self) -> str:
        return json.dumps({"window": self.window, "min_detection": self.min_detection,
                           "stages": [{"threshold": thr, "stumps": [
                               {"feature": s.feature.tolist(), "threshold": s.threshold, "polarity": s.polarity,
                                "alpha": s.alpha} for s in stumps]} for stumps, thr in self.stages]})

    @classmethod
    def from_json(cls, text: str, *, place: str = "cascade") -> Cascade:
        try:
            d = json.loads(text)
            stages = [([Stump(np.array(s["feature"], float), float(s["threshold"]), int(s["polarity"]),
                              float(s["alpha"])) for s in st["stumps"]], float(st["threshold"])) for st in d["stages"]]
            return cls(stages, int(d["window"]), float(d["min_detection"]))
        except (ValueError, KeyError, TypeError) as e:
            raise InputError(f"not a Haar cascade: {e}", place=place) from None


def _iou(a, b) -> float:
    ix = max(0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    ua = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / ua if ua > 0 else 0.0


def _best_stumps(values: np.ndarray, y: np.ndarray, wts: np.ndarray):
    """For every feature column the threshold and polarity of least weighted error (sorted
    cumulative sums); returns (errors, thresholds, polarities)."""
    order = np.argsort(values, axis=0)
    v = np.take_along_axis(values, order, axis=0)
    wp = np.where(y[order] == 1, wts[order], 0.0)
    wn = np.where(y[order] == 0, wts[order], 0.0)
    tp, tn = wp.sum(axis=0), wn.sum(axis=0)
    sp, sn = np.cumsum(wp, axis=0), np.cumsum(wn, axis=0)
    # polarity +1: "positive below the threshold" (value < t): error = negatives below + positives above
    e_pos = sn + (tp - sp)
    e_neg = sp + (tn - sn)
    # a split between equal values is no threshold: only after the last of a run of ties
    upper = np.vstack([v[1:], v[-1:] + 1.0])
    tie = upper <= v
    e_pos[tie] = np.inf
    e_neg[tie] = np.inf
    i_pos, i_neg = e_pos.argmin(axis=0), e_neg.argmin(axis=0)
    cols = np.arange(values.shape[1])
    ep, en = e_pos[i_pos, cols], e_neg[i_neg, cols]
    t_pos = (v[i_pos, cols] + upper[i_pos, cols]) / 2
    t_neg = (v[i_neg, cols] + upper[i_neg, cols]) / 2
    pol = np.where(ep <= en, 1, -1)
    return np.minimum(ep, en), np.where(pol == 1, t_pos, t_neg), pol


def train_cascade(positives: np.ndarray, negatives: np.ndarray, *, stages: int = 6, max_stumps: int = 25,
                  max_false: float = 0.4, min_detection: float = 0.995, features: int = 3000,
                  seed: int = 0) -> Cascade:
    """Train a cascade on windows (N, W, W) of positives and a pool of negatives: each stage adds
    AdaBoost stumps (over a random ``features`` subset of :func:`haar_features`) until, at the
    threshold keeping ``min_detection`` of the positives, at most ``max_false`` of its negatives
    pass; the next stage trains on the negatives the cascade still accepts."""
    rng = np.random.default_rng(seed)
    allf = haar_features(positives.shape[1])
    feats = allf[rng.choice(len(allf), size=min(features, len(allf)), replace=False)]
    casc = Cascade([], positives.shape[1], min_detection)
    ii_pos = integral(_normalise(positives))
    fv_pos = _feature_values(ii_pos, feats)
    neg = negatives
    for _ in range(stages):
        if len(neg) < 10:
            break
        neg = neg[rng.choice(len(neg), size=min(len(neg), 3 * len(positives)), replace=False)]
        fv = np.vstack([fv_pos, _feature_values(integral(_normalise(neg)), feats)])
        y = np.concatenate([np.ones(len(positives), int), np.zeros(len(neg), int)])
        w = np.where(y == 1, 0.5 / len(positives), 0.5 / len(neg))
        stumps: list[Stump] = []
        vote = np.zeros(len(y))
        thr = 0.0
        for _k in range(max_stumps):
            w = w / w.sum()
            err, th, pol = _best_stumps(fv, y, w)
            j = int(np.argmin(err))
            e = float(np.clip(err[j], 1e-10, 0.5 - 1e-10))
            alpha = 0.5 * math.log((1 - e) / e)
            pred = (pol[j] * fv[:, j] < pol[j] * th[j]).astype(int)
            w = w * np.exp(np.where(pred == y, -alpha, alpha))
            stumps.append(Stump(feats[j].copy(), float(th[j]), int(pol[j]), alpha))
            vote += alpha * pred
            thr = float(np.quantile(vote[y == 1], 1 - min_detection))
            if np.mean(vote[y == 0] >= thr) <= max_false:
                break
        casc.stages.append((stumps, thr))
        ok, _ = casc.score_windows(negatives)
        negatives = negatives[ok]
        neg = negatives
    return casc


def _handle_box(cell) -> tuple[int, int, int, int] | None:
    """The handle's pixel box in the mast camera (the renderer's segmentation: labelling)."""
    mj = cell.mujoco
    r = cell._renderer
    r.enable_segmentation_rendering()
    r.update_scene(cell.data, camera="rgbd")
    seg = r.render()
    r.disable_segmentation_rendering()
    on = (seg[..., 1] == int(mj.mjtObj.mjOBJ_GEOM)) & np.isin(seg[..., 0], list(cell.handle_geoms))
    if on.sum() < 6:
        return None
    rr, cc = np.nonzero(on)
    return int(cc.min()), int(rr.min()), int(cc.max()) + 1, int(rr.max()) + 1


def _square(box, pad: float, H: int, W: int):
    c0, r0, c1, r1 = box
    side = max(c1 - c0, r1 - r0) * pad
    cx, cy = (c0 + c1) / 2, (r0 + r1) / 2
    return int(round(cx - side / 2)), int(round(cy - side / 2)), int(round(side))


def rendered_windows(n_frames: int, *, seed: int = 0, negatives_per_frame: int = 40, window: int = WINDOW):
    """Training windows from ``n_frames`` rendered frames of random disinfection layouts, the
    robot at a random pose 0.8-2.1 m from the door: (positives, negatives, frames). Positives: the
    handle's square box (padded 20 %), also mirrored; negatives: random squares of the same frames
    that overlap the handle's box by less than a tenth (doors, walls, clutter, the floor)."""
    from dataclasses import replace

    from scipy import ndimage

    from vaplan.sim.disinfection.door_world import DOOR_X, DoorCell, generate_door_scene

    rng = np.random.default_rng(seed)
    pos, neg, frames = [], [], []
    for k in range(n_frames):
        sc = generate_door_scene(seed=int(rng.integers(1 << 30)))
        d = float(rng.uniform(0.8, 2.1))
        sc = replace(sc, start=(DOOR_X - d, sc.handle_y + float(rng.uniform(-0.35, 0.35)),
                                float(rng.uniform(-0.3, 0.3))))
        cell = DoorCell(sc, seed=k)
        f = cell.frame(depth=False)
        box = _handle_box(cell)
        cell.close()
        g = grey(f.rgb)
        H, W = g.shape
        frames.append((g, box))
        if box is not None:
            c0, r0, side = _square(box, 1.2, H, W)
            if side >= 6 and c0 >= 0 and r0 >= 0 and c0 + side <= W and r0 + side <= H:
                crop = ndimage.zoom(g[r0:r0 + side, c0:c0 + side], window / side, order=1)[:window, :window]
                if crop.shape == (window, window):
                    pos += [crop, crop[:, ::-1]]
        for _ in range(negatives_per_frame):
            side = int(rng.integers(window, min(H, W) // 2))
            c0, r0 = int(rng.integers(0, W - side)), int(rng.integers(0, H - side))
            if box is not None and _iou((c0, r0, c0 + side, r0 + side), box) > 0.1:
                continue
            crop = ndimage.zoom(g[r0:r0 + side, c0:c0 + side], window / side, order=1)[:window, :window]
            if crop.shape == (window, window):
                neg.append(crop)
    return np.array(pos), np.array(neg), frames


def load_cascade(path: str | os.PathLike = CASCADE_PATH) -> Cascade:
    """The trained cascade at ``path`` (default: the handle cascade of this package)."""
    try:
        with open(path, encoding="utf-8") as fh:
            return Cascade.from_json(fh.read(), place=str(path))
    except OSError as e:
        raise InputError(f"cannot read the Haar cascade: {e.strerror}", place=str(path)) from None


def main(argv=None) -> int:
    """Train the handle cascade on rendered frames and write it to :data:`CASCADE_PATH`."""
    import argparse

    ap = argparse.ArgumentParser(prog="python -m vaplan.sim.disinfection.door_haar")
    ap.add_argument("--frames", type=int, default=240)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=CASCADE_PATH)
    a = ap.parse_args(argv)
    pos, neg, _ = rendered_windows(a.frames, seed=a.seed)
    casc = train_cascade(pos, neg, seed=a.seed)
    with open(a.out, "w", encoding="utf-8") as fh:
        fh.write(casc.to_json())
    print(f"{len(pos)} positives, {len(neg)} negatives, {len(casc.stages)} stages, "
          f"{sum(len(s) for s, _ in casc.stages)} stumps -> {a.out}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
