"""Stereo reconstruction speed: one frame of two 1280 x 1024 images with ~10,000 points, and
frames per minute over a 20-frame series with 1 and 2 workers.

    python benchmarks/bench_reconstruct.py [--frames 20]
"""
from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from pcstrain.dic.engine import DICSettings
from pcstrain.stereo.reconstruct import StereoReconstructor
from pcstrain.stereo.series import reconstruct_series
from pcstrain.synth.render import Plane, render
from pcstrain.synth.rigs import layout_rig
from pcstrain.synth.speckle import Speckle


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=20)
    args = ap.parse_args()
    rig, R0, t0 = layout_rig(150.0, 300.0, np.radians(14.0), 2400.0, (1280, 1024))
    left, right = rig.cameras.values()
    speckle = Speckle.random(200, 160, radius=0.2, density=0.5, seed=1)
    plane_t = R0 @ np.array([-100.0, -80.0, 0.0]) + t0
    rng = np.random.default_rng(0)

    def images(e):
        pat = lambda a, b: speckle.evaluate(a / (1 + e), b)  # noqa: E731
        return [render(c, Plane(R0, plane_t), pat, rng=rng, supersample=2).astype(float) for c in (left, right)]

    t = time.perf_counter()
    recon = StereoReconstructor(rig, images(0.0), DICSettings(step=10))
    t_prep = time.perf_counter() - t
    frame_images = images(0.005)
    recon.frame(frame_images)
    t = time.perf_counter()
    f, _ = recon.frame(frame_images)
    t_frame = time.perf_counter() - t
    print(f"frame 0 (stereo, with SIFT seeds): {t_prep:.2f} s; one frame: {int(f.valid.sum())} points in {t_frame:.2f} s "
          f"(target <= 1 s for ~10,000)")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        frames = []
        for k in range(args.frames):
            paths = []
            for name, img in zip(("left", "right"), images(0.0005 * k)):
                p = tmp / f"{name}_{k:03d}.png"
                cv2.imwrite(str(p), img)
                paths.append(p)
            frames.append(paths)
        for workers in (1, 2):
            out = tmp / f"out{workers}"
            t = time.perf_counter()
            reconstruct_series(rig, frames, out, DICSettings(step=10), workers=workers)
            dt = time.perf_counter() - t
            print(f"{args.frames} frames with {workers} worker(s): {dt:.1f} s = {60 * args.frames / dt:.0f} frames/min")


if __name__ == "__main__":
    main()
