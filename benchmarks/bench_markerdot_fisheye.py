"""The tyre paper's fisheye rig calibrated from rendered marker-dot plate views: fit RMS, triangulation error.

An 15 mm marker-dot plate (7.5 mm dots, 31 x 25, larger than the field, so most views
are partial) lies at 18 poses on the contact patch (3 x 3 positions 60 mm apart, at 0
and 25 mm height, tilted up to 20 degrees), rendered 2x supersampled through both
90-degree fisheye cameras of :func:`pcstrain.synth.tyre.paper_rig` and photographed
(lighting gradient, blur 0.8 px, noise, JPEG 90). ``calibrate_stereo(..., lens="fisheye")``
fits it (the detected labels are first checked against the truth); exact projections of points on the patch (round and 20 mm up) wherever both
cameras see them are triangulated through the fit. A few minutes.

    python benchmarks/bench_markerdot_fisheye.py
"""
from __future__ import annotations

import time

import numpy as np

from pcstrain.camera.boards import BoardNotFound, calibrate_stereo, find_board, parse_board, target_points
from pcstrain.stereo.triangulate import triangulate
from pcstrain.synth.boards import look_at_pose, markerdot_pattern, photograph, render_plane_views
from pcstrain.synth.tyre import paper_rig


def main() -> None:
    spec = parse_board("markerdots:15:4:3")
    rig, R0, t0 = paper_rig("fisheye")
    cams = list(rig.cameras.values())
    middle = np.mean([c.center for c in cams], axis=0)
    rng = np.random.default_rng(4)
    poses = [look_at_pose(middle, R0 @ np.array([x, y, z]) + t0, tuple(rng.uniform(-20, 20, 2)),
                          rng.uniform(-30, 30), np.zeros(2))
             for x in (-60.0, 0.0, 60.0) for y in (-60.0, 0.0, 60.0) for z in (0.0, 25.0)]
    pattern = markerdot_pattern(spec, (-15, 15, -12, 12), dot_mm=7.5)
    t_start = time.perf_counter()
    left, right = ([photograph(r, rng) for r in render_plane_views(c, poses, pattern)] for c in cams)
    t_render = time.perf_counter()
    for cam, name, images in zip(cams, ("left", "right"), (left, right)):  # labels against the truth
        wrong, labelled, missed = 0, 0, 0
        for (R, t), img in zip(poses, images):
            try:
                det = find_board(spec, img)
            except BoardNotFound:
                missed += 1
                continue
            err = np.linalg.norm(det.image_points - cam.project(target_points(spec, det.ids) @ R.T + t), axis=1)
            wrong, labelled = wrong + int((err > 2.0).sum()), labelled + len(err)
        print(f"{name}: {len(poses) - missed} views detected, {labelled} dots labelled, {wrong} labelled wrong")
    est, report = calibrate_stereo(spec, left, right, lens="fisheye")
    t_fit = time.perf_counter()
    w, h = rig.reference.image_size
    a, b = np.meshgrid(np.linspace(-200, 200, 81), np.linspace(-150, 150, 61))
    X = np.vstack([np.column_stack([a.ravel(), b.ravel(), np.full(a.size, z)]) @ R0.T + t0 for z in (0.0, 20.0)])
    uv = [c.project(X) for c in cams]
    both = np.all([np.all((q >= 0) & (q <= [w - 1, h - 1]), axis=1) for q in uv], axis=0)
    Xe, _ = triangulate(est, [q[both] for q in uv])
    err = np.linalg.norm(Xe - X[both], axis=1)
    true_f = [c.K[0, 0] for c in cams]
    fit_f = [c.K[0, 0] for c in est.cameras.values()]
    print(f"{len(report.view_names)} of {len(poses)} views used, fit RMS {report.rms_px:.4f} px, "
          f"focal error {max(abs(f / g - 1) for f, g in zip(fit_f, true_f)) * 100:.3f} %, "
          f"baseline error {est.baseline() - rig.baseline():+.4f} mm")
    print(f"triangulation error over {both.sum()} points of the common field: median {np.median(err):.4f} mm, "
          f"p95 {np.percentile(err, 95):.4f} mm, max {err.max():.4f} mm "
          f"(render {t_render - t_start:.0f} s, calibrate {t_fit - t_render:.0f} s)")


if __name__ == "__main__":
    main()
