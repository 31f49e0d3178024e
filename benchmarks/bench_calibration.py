"""Stereo calibration from marker-dot plates seen in part: accuracy against the rendering cameras, and time.

    python benchmarks/bench_calibration.py [--size 2448x2048] [--views 20] [--white-on-black] [--folder DIR]

Renders (once, not timed) a converging pair and ``--views`` partial views of a 10 mm
marker-dot plate with a lighting gradient of +-30 %, blur 0.8 px and noise, written as
JPEG files of quality 90 (into ``--folder``, kept and reused there, or a temporary
folder). Then times what ``pcstrain calibrate stereo`` does with them:
reading the files, detection, the initial estimates and the bundle adjustment, and
prints the errors. numba's kernels are loaded (or, on a fresh install, compiled) before
the timed part, and that time is printed on its own.
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from pcstrain.camera.boards import calibrate_stereo, find_board, parse_board
from pcstrain.camera.model import Camera
from pcstrain.io.images import read_grey_u8_all
from pcstrain.synth.boards import markerdot_pattern, photograph, plate_poses, render_plane_views
from pcstrain.synth.rigs import look_at


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", default="2448x2048")
    ap.add_argument("--views", type=int, default=20)
    ap.add_argument("--white-on-black", action="store_true")
    ap.add_argument("--folder", type=Path, help="keep the rendered images here and reuse them on the next run")
    args = ap.parse_args()
    if args.folder is None:
        with tempfile.TemporaryDirectory(prefix="bench_calibration_") as folder:
            run(args, Path(folder))
    else:
        args.folder.mkdir(parents=True, exist_ok=True)
        run(args, args.folder)


def run(args: argparse.Namespace, folder: Path) -> None:
    w, h = (int(v) for v in args.size.split("x"))
    f = 3500.0 * w / 1920
    spec = parse_board("markerdots:10:4:3")
    aim = np.array([0.0, 0.0, 450.0])
    cams = []
    for x, df, dist in ((-100.0, 0.0, [-0.08, 0.12, 0.0003, -0.0002, 0]), (100.0, 0.015, [-0.06, 0.08, -0.0002, 0.0003, 0])):
        R, t = look_at([x, 0.0, 0.0], aim, up=(0, -1, 0))
        K = [[f * (1 + df), 0, w / 2 - 3 + 8 * df * 100], [0, f * (1 + df), h / 2 + 4], [0, 0, 1]]
        cams.append(Camera(K=K, dist=dist, R=R, t=t, image_size=(w, h)))
    # Plate 1.2x the field of view at this focal length: 50-70 % of its dots in view.
    rows = int(round(8 * (h / w) / (1200 / 1920)))
    extent = (-12, 12, -rows, rows)
    pattern = markerdot_pattern(spec, extent, dot_mm=5.0, white_on_black=args.white_on_black)
    poses = plate_poses(np.array([c.center for c in cams]), aim, args.views, np.random.default_rng(2))
    t0 = time.perf_counter()
    rng = np.random.default_rng(1)
    tag = f"{w}x{h}_{'wob' if args.white_on_black else 'bow'}"
    files = [[folder / f"{tag}_{side}_{k:02d}.jpg" for k in range(args.views)] for side in ("left", "right")]
    if not all(p.is_file() for fs in files for p in fs):
        for fs, c in zip(files, cams):
            for path, r in zip(fs, render_plane_views(c, poses, pattern)):
                # photograph()'s own JPEG step is this encoding, decoded: the files hold its pixels.
                cv2.imwrite(str(path), photograph(r, rng, jpeg_quality=None), [cv2.IMWRITE_JPEG_QUALITY, 90])
    t_render = time.perf_counter() - t0
    t0 = time.perf_counter()
    find_board(spec, np.asarray(cv2.imread(str(files[0][0]), cv2.IMREAD_GRAYSCALE)))
    cams[0].project(np.zeros((1, 3)) + [0, 0, 400.0])
    cams[0].pixels_to_normalized(np.zeros((1, 2)))
    t_numba = time.perf_counter() - t0
    t0, c0 = time.perf_counter(), time.process_time()
    left, right = (read_grey_u8_all(fs) for fs in files)
    t_read, c_read = time.perf_counter() - t0, time.process_time() - c0
    rig, report = calibrate_stereo(spec, left, right, [p.name for p in files[0]], right_names=[p.name for p in files[1]])
    t_cal, c_cal = time.perf_counter() - t0, time.process_time() - c0
    R_rel = cams[1].R @ cams[0].R.T
    t_rel = cams[1].t - R_rel @ cams[0].t
    est = list(rig.cameras.values())
    f_err = max(abs(e.K[i, i] / c.K[i, i] - 1) for e, c in zip(est, cams) for i in (0, 1)) * 100
    pp_err = max(np.linalg.norm(e.K[:2, 2] - c.K[:2, 2]) for e, c in zip(est, cams))
    b_err = abs(np.linalg.norm(est[1].t) / np.linalg.norm(t_rel) - 1) * 100
    ang = np.degrees(np.arccos(np.clip((np.trace(est[1].R.T @ R_rel) - 1) / 2, -1, 1)))
    print(f"{args.views} views of {w}x{h} ({'white on black' if args.white_on_black else 'black on white'}), "
          f"{len(report.view_names)} used")
    print(f"focal length error {f_err:.4f} % (floor 0.1), principal point {pp_err:.3f} px (floor 2), "
          f"baseline {b_err:.4f} % (floor 0.1), rotation {ang:.4f} deg (floor 0.02), RMS {report.rms_px:.4f} px (floor 0.1)")
    # CPU seconds (all threads) stay meaningful when other jobs share the machine; wall time does not.
    stages = {"reading": (t_read, c_read), **report.seconds}
    print(f"calibration (reading, detection, bundle adjustment) {t_cal:.1f} s wall, {c_cal:.1f} s CPU "
          f"(target 30 s wall on 2 cores): " + ", ".join(f"{k} {v[0]:.1f} s wall / {v[1]:.1f} s CPU" for k, v in stages.items()))
    print(f"rendering {t_render:.0f} s, numba kernels loaded or compiled before timing {t_numba:.1f} s")


if __name__ == "__main__":
    main()
