"""Wide-angle lenses calibrated from rendered boards: reprojection RMS and triangulation error.

Renders an 11 x 8 chessboard (12 mm squares) at ten poses spread over the whole field of a
100 mm stereo pair of 90-degree cameras (1280 x 1024, f = 729 px, ~10 % barrel at the
corners), detects the corners, calibrates with ``--lens`` and triangulates exact
projections of points across the left image (corners included) at 250-400 mm. Slow
(rendering and detection): a few minutes.

    python benchmarks/bench_lens.py [rational|fisheye|standard ...]
"""
from __future__ import annotations

import sys
import time

import numpy as np

from pcstrain.camera.boards import calibrate_stereo, parse_board
from pcstrain.stereo.triangulate import triangulate
from pcstrain.synth.rigs import field_board_poses, field_board_views, wide_angle_stereo_rig


def main(lenses: list[str]) -> None:
    spec = parse_board("chessboard:11:8:12")
    for lens in lenses:
        truth_lens = "fisheye" if lens == "fisheye" else "rational"
        rig = wide_angle_stereo_rig(truth_lens)
        t0 = time.perf_counter()
        left, right = field_board_views(rig, spec, field_board_poses(rig, spec, reach=0.57))
        t1 = time.perf_counter()
        est, report = calibrate_stereo(spec, left, right, lens=lens)
        t2 = time.perf_counter()
        cam = rig.cameras["left"]
        w, h = cam.image_size
        u, v = np.meshgrid(np.linspace(5, w - 6, 33), np.linspace(5, h - 6, 27))
        o, d = cam.rays(np.column_stack([u.ravel(), v.ravel()]))
        print(f"{lens} fit to a {truth_lens} lens: {len(report.view_names)} views, RMS {report.rms_px:.4f} px, "
              f"baseline error {est.baseline() - rig.baseline():+.4f} mm (render {t1 - t0:.0f} s, calibrate {t2 - t1:.0f} s)")
        for Z in (250.0, 300.0, 400.0):
            X = o + d * (Z / d[:, 2:3])
            uv = [c.project(X) for c in rig.cameras.values()]
            seen = np.all([np.all((q >= 0) & (q <= [w - 1, h - 1]), axis=1) for q in uv], axis=0)
            Xe, _ = triangulate(est, [q[seen] for q in uv])
            err = np.linalg.norm(Xe - X[seen], axis=1)
            print(f"  Z {Z:.0f} mm: {seen.sum()} points, error rms {np.sqrt(np.mean(err ** 2)):.4f} mm, "
                  f"max {err.max():.4f} mm")


if __name__ == "__main__":
    main(sys.argv[1:] or ["rational", "fisheye"])
