"""Where the wide-lens triangulation error comes from, and the figure against the 0.01 mm floor.

The tyre paper's rig with 90-degree lenses (729 px, ~10 % barrel at the corners;
``tests/test_lens.py``'s scene), calibrated by the bundle adjustment
(:func:`pcstrain.camera.boards.calibrate_detections`), then exact pixels of the deflected
liner triangulated through the fitted cameras over the whole common field. Stages:

1. true cameras, exact pixels: the undistortion inverse and the triangulation alone;
2. corner noise 0-0.02 px and 1-4x the views: the calibration's scatter. The corner
   precision rendered boards through this lens detect to is measured by the slow
   ``tests/test_lens.py::test_rendered_corners_through_a_90_degree_lens``;
3. end to end: the same 59 views rendered through the fisheye lenses (2x and 6x
   supersampled, 0.5 grey-level noise, 8-bit), detected and calibrated (the slow
   ``test_rendered_boards_through_a_90_degree_lens_triangulate_within_0_01_mm``).

    python benchmarks/bench_lens_budget.py [fisheye|rational ...]   (rational: about 1 min CPU per fit;
    the rendered stage takes about 10 min CPU)
"""
from __future__ import annotations

import sys
import time

import numpy as np

from pcstrain.camera.boards import calibrate_detections, detect
from pcstrain.stereo.triangulate import triangulate
from pcstrain.synth.tyre import paper_board_detections, paper_board_images, paper_rig


def liner_error(lens: str, noise: float, repeats: int,
                supersample: int | None = None) -> tuple[float, float, float, float, int, float]:
    """(fit RMS px, triangulation rms, max mm, max mm through the true cameras, views, bundle CPU s);
    with ``supersample`` the views are rendered through fisheye lenses and detected instead."""
    rig, R0, t0 = paper_rig("fisheye" if supersample else lens)
    spec, poses, dets = paper_board_detections(rig, R0, t0, noise, repeats)
    if supersample:
        images = paper_board_images(rig, spec, poses, supersample=supersample, noise=0.5)
        dets = {n: [None if img is None else detect(spec, img) for img in imgs] for n, imgs in images.items()}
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
        for noise, repeats in ((0.0, 1), (0.01, 1), (0.02, 1), (0.02, 2), (0.01, 2), (0.01, 4)):
            rms_px, rms, mx, exact, n, cpu = liner_error(lens, noise, repeats)
            print(f"{lens:8s} corner noise {noise:.3f} px, {n:3d} views: fit RMS {rms_px:.4f} px, triangulation "
                  f"rms {rms:.4f} mm, max {mx:.4f} mm; true cameras {exact:.1e} mm (bundle {cpu:.0f} s CPU)", flush=True)
        for ss in (2, 6):
            rms_px, rms, mx, _, n, cpu = liner_error(lens, 0.0, 1, ss)
            print(f"{lens:8s} rendered through fisheye lenses {ss}x supersampled, {n:3d} views: fit RMS {rms_px:.4f} px, "
                  f"triangulation rms {rms:.4f} mm, max {mx:.4f} mm (bundle {cpu:.0f} s CPU)", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or ["fisheye"])
