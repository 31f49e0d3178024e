"""Soak: a long series end to end (images -> 3-D points -> strain), memory flat over time.

Peak RSS is sampled as frames finish (frame 20 and the last), then after the outputs
and the strain of the whole series are written.

    python benchmarks/bench_soak.py [--frames 200]
"""
from __future__ import annotations

import argparse
import resource
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from pcstrain.analysis.strain import surface_strain
from pcstrain.dic.engine import DICSettings
from pcstrain.io.strain_table import write_strain_csv
from pcstrain.pipeline.run import reconstruct_series
from pcstrain.synth.render import Plane, render
from pcstrain.synth.rigs import layout_rig
from pcstrain.synth.speckle import Speckle


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=200)
    args = ap.parse_args()
    rig, R0, t0 = layout_rig(150.0, 300.0, np.radians(14.0), 1300.0, (640, 480))
    left, right = rig.cameras.values()
    speckle = Speckle.random(200, 160, radius=0.4, density=0.5, seed=1)
    plane_t = R0 @ np.array([-100.0, -80.0, 0.0]) + t0
    rng = np.random.default_rng(0)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        t = time.perf_counter()
        frames = []
        for k in range(args.frames):
            e = 0.00005 * k  # a slow test: strain creeping up frame by frame
            pattern = lambda a, b, e=e: speckle.evaluate(a / (1 + e), b)  # noqa: E731
            paths = []
            for name, cam in (("left", left), ("right", right)):
                p = tmp / f"{name}_{k:04d}.png"
                cv2.imwrite(str(p), render(cam, Plane(R0, plane_t), pattern, rng=rng, supersample=1))
                paths.append(p)
            frames.append(paths)
        print(f"rendered {args.frames} frame pairs in {time.perf_counter() - t:.0f} s")
        samples = {}

        def progress(k: int, n: int) -> None:
            if k in (20, n):
                samples[k] = peak_rss_mb()

        t = time.perf_counter()
        series = reconstruct_series(rig, frames, tmp / "out", DICSettings(step=12), progress=progress)
        after_outputs = peak_rss_mb()
        field = surface_strain(series, "plane")
        write_strain_csv(field, tmp / "out" / "strain.csv")
        dt = time.perf_counter() - t
        last = args.frames - 1
        print(f"{args.frames} frames x {series.n_points} points end to end in {dt:.0f} s "
              f"({60 * args.frames / dt:.0f} frames/min)")
        print(f"peak RSS: frame 20 {samples[20]:.0f} MB, frame {last} {samples[last]:.0f} MB "
              f"({100 * (samples[last] / samples[20] - 1):+.1f} %); after writing the outputs {after_outputs:.0f} MB, "
              f"after the strain of the series {peak_rss_mb():.0f} MB")
        print(f"last frame mean e_xx {np.nanmean(field['e_xx'][-1]):+.5f} (applied {0.00005 * last:+.5f})")


if __name__ == "__main__":
    main()
