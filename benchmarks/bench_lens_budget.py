"""Where the wide-lens triangulation error comes from, and the figure against the 0.01 mm floor.

The tyre paper's rig with 90-degree lenses (729 px, ~10 % barrel at the corners;
``tests/test_lens.py``'s scene), calibrated by the bundle adjustment
(:func:`pcstrain.camera.boards.calibrate_detections`), then exact pixels of the deflected
liner triangulated through the fitted cameras over the whole common field. Stages:

1. the corner precision of rendered boards through the lens (0.5 grey-level noise,
   2x supersampled, detected and refined as ``calibrate`` does), against the exact projections;
2. true cameras, exact pixels: the undistortion inverse and the triangulation alone;
3. corner noise 0-0.02 px and 1-2x the views: the calibration's scatter.

    python benchmarks/bench_lens_budget.py [fisheye|rational ...]
"""
from __future__ import annotations

import sys
import time

import numpy as np

from pcstrain.camera.boards import calibrate_detections, find_board, target_points
from pcstrain.camera.rig import Rig
from pcstrain.stereo.triangulate import triangulate
from pcstrain.synth.rigs import field_board_views
from pcstrain.synth.tyre import paper_board_detections, paper_rig


def corner_precision(lens: str, n_views: int = 6) -> np.ndarray:
    """Detected minus exact corner pixels (N, 2) on rendered single-camera views of the left camera."""
    rig, R0, t0 = paper_rig(lens)
    spec, poses, _ = paper_board_detections(rig, R0, t0, 0.0)
    cam = rig.reference
    own = [(R, t) for R, t, who in poses if who == [0]][:n_views]
    images, = field_board_views(Rig({"left": cam}), spec, own, noise=0.5, supersample=2)
    errs = []
    for img, (R, t) in zip(images, own):
        d = find_board(spec, img)
        errs.append(d.image_points - cam.project(target_points(spec, d.ids) @ R.T + t))
    return np.vstack(errs)


def liner_error(lens: str, noise: float, repeats: int) -> tuple[float, float, float, float, int, float]:
    """(fit RMS px, triangulation rms, max mm, max mm through the true cameras, views, bundle CPU s)."""
    rig, R0, t0 = paper_rig(lens)
    spec, poses, dets = paper_board_detections(rig, R0, t0, noise, repeats)
    size = rig.reference.image_size
    files = {n: [f"{n}_{k}" for k in range(len(poses))] for n in dets}
    t_cpu = time.process_time()
    est, report = calibrate_detections(spec, dets, {n: size for n in dets}, files, lens=lens)
    cpu = time.process_time() - t_cpu
    w, h = size
    a, b = np.meshgrid(np.linspace(-200, 200, 81), np.linspace(-150, 150, 61))
    X = np.vstack([(np.column_stack([a.ravel(), b.ravel(), np.full(a.size, z)])) @ R0.T + t0 for z in (0.0, 20.0)])
    uv = [c.project(X) for c in rig.cameras.values()]
    both = np.all([np.all((q >= 0) & (q <= [w - 1, h - 1]), axis=1) for q in uv], axis=0)
    err = np.linalg.norm(triangulate(est, [q[both] for q in uv])[0] - X[both], axis=1)
    exact = np.linalg.norm(triangulate(rig, [q[both] for q in uv])[0] - X[both], axis=1)
    return report.rms_px, float(np.sqrt(np.mean(err ** 2))), float(err.max()), float(exact.max()), len(poses), cpu


def main(lenses: list[str]) -> None:
    for lens in lenses:
        e = corner_precision(lens)
        print(f"{lens:8s} rendered corners: {len(e)} in 6 views, bias ({e[:, 0].mean():+.4f}, {e[:, 1].mean():+.4f}) px, "
              f"rms x {np.sqrt(np.mean(e[:, 0] ** 2)):.4f} y {np.sqrt(np.mean(e[:, 1] ** 2)):.4f} px, "
              f"max {np.abs(e).max():.4f} px", flush=True)
        for noise, repeats in ((0.0, 1), (0.01, 1), (0.02, 1), (0.02, 2)):
            rms_px, rms, mx, exact, n, cpu = liner_error(lens, noise, repeats)
            print(f"{lens:8s} corner noise {noise:.3f} px, {n:3d} views: fit RMS {rms_px:.4f} px, triangulation "
                  f"rms {rms:.4f} mm, max {mx:.4f} mm; true cameras {exact:.1e} mm (bundle {cpu:.0f} s CPU)", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or ["fisheye", "rational"])
