"""Bin-picking perception benchmark (thesis Ch. 4) on MuJoCo-rendered scenes, both detect methods.

Scenes (:mod:`vaplan.sim.scenes`): 3-8 objects 1-6 cm tall, textured or plain table, shadows from
an off-axis light, camera 0.4-0.7 m up with 0-5 degrees of tilt, 640x480; per scene class
(uncluttered / cluttered) and per depth-artefact level (1 / 4 / 8 % invalid pixels in clusters at
depth edges and on dark objects, plus noise), for ``"height"`` (the default) and ``"thesis"``:
detection rate (IoU >= 0.5), mean IoU (all objects; misses count 0 or their best overlap),
grasp-angle error (deg, elongated flat-topped objects), plane-distance error (cm, RANSAC
``plane_distance``; histogram for the thesis rows) and the ``detect`` CPU time per frame
(``time.process_time``, one core; target <= 50 ms). ``write_misses(path)`` draws typical misses.

Run: ``python -m benchmarks.bench_vision [N_SCENES]`` (prints a table) or via ``make bench``.
"""

from __future__ import annotations

import statistics
import sys
import time

import numpy as np

N_SCENES = 10
LEVELS = ("low", "medium", "high")
METHODS = ("height", "thesis")


def _frames(n_scenes: int):
    from vaplan.sim.scenes import generate_scene, render  # sets MUJOCO_GL

    out = []
    for cluttered in (False, True):
        for k in range(n_scenes):
            sc = generate_scene(3 + (k * 5) % 6, cluttered=cluttered, seed=500 + k, camera_height=None,
                                tilt_deg=None, table=None)
            out.append((cluttered, render(sc)))
    return out


def evaluate(n_scenes: int = N_SCENES):
    """Per (method, class, level): the scores (dict) and the frames' per-object results."""
    import cv2

    from vaplan.sim.scenes import add_sensor_noise
    from vaplan.vision import detect, plane_distance
    from vaplan.vision.evaluate import score_frame

    cv2.setNumThreads(1)
    frames = _frames(n_scenes)
    rows, misses = [], []
    for level in LEVELS:
        noisy = [(cl, f, *add_sensor_noise(f, invalid=level, seed=i)) for i, (cl, f) in enumerate(frames)]
        for method in METHODS:
            for cluttered in (False, True):
                times, rates, ious, angles, planes, fps = [], [], [], [], [], []
                for cl, f, rgb, depth in noisy:
                    if cl != cluttered:
                        continue
                    detect(rgb, depth, method)  # warm
                    t = time.process_time()
                    regions = detect(rgb, depth, method)
                    times.append(time.process_time() - t)
                    s = score_frame(regions, f.object_masks, f.grasp_angles)
                    rates.append(s.detection_rate)
                    ious += [o.iou for o in s.objects]
                    angles += [o.angle_error_deg for o in s.objects if o.angle_error_deg is not None]
                    pm = "ransac" if method == "height" else "histogram"
                    planes.append(abs(float(plane_distance(depth, method=pm)) - f.plane_distance) * 100)
                    fps.append(s.false_positives)
                    if method == "height":
                        misses += [(f, rgb, regions, o) for o in s.objects if not o.detected]
                rows.append({
                    "method": method, "class": "cluttered" if cluttered else "uncluttered", "level": level,
                    "detection_rate": float(np.mean(rates)), "mean_iou": float(np.mean(ious)),
                    "angle_median": float(np.median(angles)) if angles else float("nan"),
                    "angle_p90": float(np.percentile(angles, 90)) if angles else float("nan"),
                    "n_angles": len(angles), "plane_error_cm": float(max(planes)),
                    "false_positives": float(np.mean(fps)), "cpu_s": float(statistics.median(times)),
                })
    return rows, misses


def write_misses(misses, path, *, k: int = 4) -> None:
    """A small PNG of up to ``k`` missed objects: the image crop (left) with the object's true outline
    (green) and the detected regions' outlines (white)."""
    import cv2

    tiles = []
    for f, rgb, regions, o in misses[:k]:
        m = f.object_masks[o.index].astype(np.uint8)
        ys, xs = np.nonzero(m)
        cy, cx = int(ys.mean()), int(xs.mean())
        y0, x0 = max(0, cy - 60), max(0, cx - 80)
        img = rgb.copy()
        for r in regions:
            cnt, _ = cv2.findContours(r.mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
            cv2.drawContours(img, cnt, -1, (255, 255, 255), 1)
        cnt, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        cv2.drawContours(img, cnt, -1, (0, 255, 0), 1)
        tile = np.zeros((120, 160, 3), np.uint8)
        crop = img[y0:y0 + 120, x0:x0 + 160]
        tile[:crop.shape[0], :crop.shape[1]] = crop
        tiles.append(tile)
    if tiles:
        img = np.hstack(tiles)
        try:  # a 64-colour palette keeps the committed picture small
            from PIL import Image

            Image.fromarray(img).quantize(64).save(str(path), optimize=True)
        except ImportError:
            cv2.imwrite(str(path), img[:, :, ::-1], [cv2.IMWRITE_PNG_COMPRESSION, 9])


def _coverage_rows() -> list[dict]:
    """Fig. 4.4: fraction of pixels near a stage-1 / stage-2 edge (7x7 neighbourhood)."""
    import cv2
    from skimage import data

    from vaplan.vision.color import color_segmentation

    rows = []
    for name in ("astronaut", "coffee", "chelsea"):
        img = np.ascontiguousarray(getattr(data, name)())
        t = time.perf_counter()
        seg = color_segmentation(img)
        dt = time.perf_counter() - t
        k = np.ones((7, 7), np.uint8)
        c1 = cv2.dilate(seg.stage1.astype(np.uint8), k) > 0
        c2 = cv2.dilate(seg.stage2.astype(np.uint8), k) > 0
        rows.append({
            "benchmark": f"vision.fig4_4.{name}", "median_s": dt,
            "target": "stage coverage mostly disjoint (Fig. 4.4)", "baseline": None, "ratio": None,
            "note": (f"{img.shape[1]}x{img.shape[0]}: stage-1 coverage {c1.mean():.3f}, stage-2 "
                     f"{c2.mean():.3f}, both {np.mean(c1 & c2):.3f}, union {np.mean(c1 | c2):.3f}"),
        })
    return rows


def run(n_scenes: int = N_SCENES) -> list[dict]:
    rows, _ = evaluate(n_scenes)
    base = {(r["class"], r["level"]): r for r in rows if r["method"] == "thesis"}
    out = []
    for r in rows:
        b = base[(r["class"], r["level"])]
        target = {"uncluttered": 0.95, "cluttered": 0.80}[r["class"]]
        out.append({
            "benchmark": f"vision.detect.{r['method']}.{r['class']}.{r['level']}",
            "median_s": r["cpu_s"],
            "target": f"detection >= {target}, mean IoU >= 0.85, angle median <= 3 deg, plane <= 0.5 cm, "
                      "<= 0.050 s CPU per 640x480 frame",
            "baseline": "thesis method, same frames",
            "ratio": r["cpu_s"] / b["cpu_s"] if b["cpu_s"] > 0 else None,
            "note": (f"{n_scenes} scenes; detection {r['detection_rate']:.2f}, mean IoU {r['mean_iou']:.2f}, "
                     f"angle error median {r['angle_median']:.1f} deg (p90 {r['angle_p90']:.1f}, n={r['n_angles']}), "
                     f"plane error max {r['plane_error_cm']:.2f} cm, false pos./frame {r['false_positives']:.2f}"),
            **{k: r[k] for k in ("detection_rate", "mean_iou", "angle_median", "plane_error_cm")},
        })
    return out + _coverage_rows()


if __name__ == "__main__":  # pragma: no cover
    n = int(sys.argv[1]) if len(sys.argv) > 1 else N_SCENES
    rows, misses = evaluate(n)
    print(f"{'method':7s} {'class':12s} {'level':7s} det   mIoU  ang(med/p90)  plane  fp    cpu")
    for r in rows:
        print(f"{r['method']:7s} {r['class']:12s} {r['level']:7s} {r['detection_rate']:.2f}  {r['mean_iou']:.2f}  "
              f"{r['angle_median']:4.1f}/{r['angle_p90']:4.1f}    {r['plane_error_cm']:.2f}  "
              f"{r['false_positives']:.2f}  {r['cpu_s'] * 1000:.0f} ms")
    if len(sys.argv) > 2:
        write_misses(misses, sys.argv[2])
