"""Point-cloud strain throughput: 100,000 points x 100 frames, plane and cylinder.

    python benchmarks/bench_strain.py [--points 100000] [--frames 100]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from pcstrain.analysis.strain import surface_strain
from pcstrain.points import PointSeries


def _plane(n: int, frames: int, rng: np.random.Generator) -> PointSeries:
    side = int(np.sqrt(n))
    g = np.mgrid[0:side, 0:side].reshape(2, -1).T * 0.5
    ref = np.column_stack([g, 300 + 0.001 * g[:, 0] ** 2])
    steps = np.linspace(0, 0.02, frames)
    pos = np.stack([ref * [1 + e, 1 - 0.3 * e, 1] for e in steps]) + rng.normal(0, 0.002, (frames, len(ref), 3))
    return PointSeries.from_arrays(pos)


def _cylinder(n: int, frames: int, rng: np.random.Generator) -> PointSeries:
    nz = int(np.sqrt(n / 2))
    nt = n // nz
    th, z = np.meshgrid(np.linspace(-np.pi / 2, np.pi / 2, nt), np.linspace(0, 150, nz))
    ref = np.column_stack([37.5 * np.cos(th.ravel()), 37.5 * np.sin(th.ravel()), z.ravel()])
    steps = np.linspace(0, -0.05, frames)
    pos = np.stack([ref * [1 - 0.4 * e, 1 - 0.4 * e, 1 + e] for e in steps]) + rng.normal(0, 0.002, (frames, len(ref), 3))
    return PointSeries.from_arrays(pos)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--frames", type=int, default=100)
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    for name, make in (("plane", _plane), ("cylinder", _cylinder)):
        series = make(args.points, args.frames, rng)
        t0 = time.perf_counter()
        field = surface_strain(series, name)
        dt = time.perf_counter() - t0
        pf = series.n_points * series.n_frames
        print(f"{name:8s} {series.n_points} points x {series.n_frames} frames, {len(field.mesh.triangles)} triangles: "
              f"{dt:6.1f} s  ({pf / dt / 1e6:.2f} M point-frames/s; target <= 60 s)")


if __name__ == "__main__":
    main()
