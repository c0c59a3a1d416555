"""Bin-picking perception benchmark (thesis Ch. 4) on MuJoCo-rendered scenes.

Per scene class (uncluttered / cluttered, 6 objects, RGB-D sensor noise added): detection rate
(IoU >= 0.5), mean IoU of detected objects, grasp-angle error (deg, elongated objects with a flat
top), plane-distance error (cm) and ``detect`` frame time at 640x480 (median; target <= 100 ms).
Also Fig. 4.4's stage-1 vs stage-2 edge coverage on scikit-image's bundled sample images.

Run: ``python -m benchmarks.bench_vision`` (prints a table) or via ``make bench`` (``run()``).
"""

from __future__ import annotations

import statistics
import time

import numpy as np

N_SCENES = 8
N_OBJECTS = 6


def _scene_rows() -> list[dict]:
    from vaplan.vision import detect, plane_distance
    from vaplan.vision.evaluate import score_frame
    from vaplan.vision.scenes import add_sensor_noise, generate_scene, render  # sets MUJOCO_GL

    rows = []
    for cluttered in (False, True):
        name = "cluttered" if cluttered else "uncluttered"
        times, rates, ious, angle_errs, plane_errs, fps = [], [], [], [], [], []
        for seed in range(N_SCENES):
            f = render(generate_scene(N_OBJECTS, cluttered=cluttered, seed=100 + seed))
            rgb, depth = add_sensor_noise(f, seed=seed)
            detect(rgb, depth)  # warm
            reps = []
            for _ in range(3):
                t = time.perf_counter()
                regions = detect(rgb, depth)
                reps.append(time.perf_counter() - t)
            times.append(statistics.median(reps))
            s = score_frame(regions, f.object_masks, f.grasp_angles)
            rates.append(s.detection_rate)
            ious += [o.iou for o in s.objects if o.detected]
            angle_errs += [o.angle_error_deg for o in s.objects if o.angle_error_deg is not None]
            plane_errs.append(abs(plane_distance(depth) - f.plane_distance) * 100)
            fps.append(s.false_positives)
        med_t = statistics.median(times)
        rows.append(
            {
                "benchmark": f"vision.detect.{name}",
                "median_s": med_t,
                "target": "<= 0.100 s per 640x480 frame",
                "baseline": None,
                "ratio": None,
                "note": (
                    f"{N_SCENES} scenes x {N_OBJECTS} objects, RGB-D noise; detection rate "
                    f"{np.mean(rates):.2f}, IoU (detected) {np.mean(ious) if ious else 0:.2f}, "
                    f"grasp-angle error median {np.median(angle_errs) if angle_errs else float('nan'):.1f} deg "
                    f"(p90 {np.percentile(angle_errs, 90) if angle_errs else float('nan'):.1f}, n={len(angle_errs)}), "
                    f"plane distance error max {max(plane_errs):.2f} cm, "
                    f"false positives/frame {np.mean(fps):.2f}"
                ),
                "detection_rate": float(np.mean(rates)),
                "iou": float(np.mean(ious)) if ious else 0.0,
                "angle_error_deg_median": float(np.median(angle_errs)) if angle_errs else None,
                "plane_error_cm_max": float(max(plane_errs)),
            }
        )
    return rows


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
        rows.append(
            {
                "benchmark": f"vision.fig4_4.{name}",
                "median_s": dt,
                "target": "stage coverage mostly disjoint (Fig. 4.4)",
                "baseline": None,
                "ratio": None,
                "note": (
                    f"{img.shape[1]}x{img.shape[0]}: stage-1 coverage {c1.mean():.3f}, stage-2 "
                    f"{c2.mean():.3f}, both {np.mean(c1 & c2):.3f}, union {np.mean(c1 | c2):.3f}"
                ),
            }
        )
    return rows


def run() -> list[dict]:
    return _scene_rows() + _coverage_rows()


if __name__ == "__main__":  # pragma: no cover
    for r in run():
        print(f"{r['benchmark']:32s} {r['median_s'] * 1000:8.1f} ms  {r['note']}")
