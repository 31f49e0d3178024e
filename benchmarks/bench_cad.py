"""CAD comparison speed: 1,000,000 measured points against a 100,000-face mesh.

    python benchmarks/bench_cad.py [--points 1000000]

Times the exact point-to-mesh distances alone (open3d ray-casting scene, against
trimesh's closest-point query on a sample for scale) and the whole comparison:
global alignment, robust point-to-plane ICP on exact closest points, distances.
"""
from __future__ import annotations

import argparse
import time

import cv2
import numpy as np
import trimesh

from pcstrain.cad.compare import compare
from pcstrain.cad.meshes import CadMesh


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=1_000_000)
    args = ap.parse_args()
    n = 225
    x, y = np.meshgrid(np.linspace(-50, 50, n), np.linspace(-40, 40, n))
    z = 3 * np.sin(x / 8) * np.cos(y / 6)
    V = np.column_stack([x.ravel(), y.ravel(), z.ravel()])
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1))
    a = (j * n + i).ravel()
    F = np.vstack([np.column_stack([a, a + 1, a + n]), np.column_stack([a + 1, a + n + 1, a + n])])
    t0 = time.perf_counter()
    mesh = CadMesh(V, F)
    t_build = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    idx = rng.integers(0, len(F), args.points)
    P = np.einsum("nk,nkj->nj", rng.dirichlet([1, 1, 1], args.points), V[F[idx]]) + rng.normal(0, 0.05, (args.points, 3))
    R = cv2.Rodrigues(np.radians(2.0) * np.array([0.0, 0.6, 0.8]))[0]
    cloud = (P - [1.0, 0.5, 0.0]) @ R
    t0 = time.perf_counter()
    mesh.signed_distance(P)
    t_dist = time.perf_counter() - t0
    sample = P[:20000]
    t0 = time.perf_counter()
    trimesh.proximity.closest_point(trimesh.Trimesh(V, F, process=False), sample)
    t_tm = (time.perf_counter() - t0) * args.points / len(sample)
    t0 = time.perf_counter()
    result = compare(cloud, mesh)
    report, reg = result.report, result.registration
    t_all = time.perf_counter() - t0
    print(f"mesh {len(F)} faces (scene built in {t_build:.2f} s), cloud {args.points} points")
    print(f"distances only : {t_dist:6.2f} s   (trimesh closest_point, extrapolated: {t_tm:6.1f} s)")
    print(f"full comparison: {t_all:6.2f} s   ({reg.iterations} ICP iterations; target <= 20 s)"
          f"  RMSE {report['rmse_mm']:.4f} mm, p99 {report['p99_mm']:.4f} mm")


if __name__ == "__main__":
    main()
