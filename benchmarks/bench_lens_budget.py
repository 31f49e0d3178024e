"""Where the wide-lens triangulation error comes from: calibration, undistortion inverse or triangulation.

The tyre paper's rig with 90-degree lenses (``tests/test_lens.py``'s scene): board corners
projected exactly, plus Gaussian noise, calibrated with OpenCV's stereo fit, then points
of the deflected liner triangulated through the fitted cameras. Stages measured apart:

1. true cameras, exact pixels: the undistortion inverse and the triangulation alone;
2. noise-free corners: the lens model's fit (calibration without noise);
3. corner noise 0.005-0.02 px and 1-4x the shared views: the estimate's scatter.

    python benchmarks/bench_lens_budget.py [rational|fisheye]
"""
from __future__ import annotations

import sys

import numpy as np

from pcstrain.camera.boards import _calibrate_pair, object_points, parse_board
from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Rig
from pcstrain.stereo.triangulate import triangulate
from pcstrain.synth.boards import look_at_pose
from pcstrain.synth.rigs import field_board_poses
from pcstrain.synth.tyre import paper_rig


def measure(lens: str, noise: float, repeats: int = 1, seed: int = 2) -> tuple[float, float, float, int]:
    rig, R0, t0 = paper_rig(lens)
    spec = parse_board("chessboard:11:8:12")
    obj = object_points(spec).astype(np.float32)
    rng = np.random.default_rng(seed)
    cams = list(rig.cameras.values())
    size = rig.reference.image_size
    w, h = size

    def seen(c, X):
        uv = c.project(X)
        return bool(np.all((uv >= 1) & (uv <= [w - 2, h - 2])))

    def corners(c, R, t):
        return (c.project(obj @ R.T + t) + rng.normal(0, noise, (len(obj), 2))).astype(np.float32)

    singles = []
    for c in cams:
        own = [p for p in field_board_poses(Rig({"c": c}), spec, distance=250.0, reach=0.57, grid=(4, 3))
               if seen(c, obj @ p[0].T + p[1])]
        own = own * repeats
        singles.append(([obj] * len(own), [corners(c, *p) for p in own]))
    middle = np.mean([c.center for c in cams], axis=0)
    shared = []
    for _ in range(repeats):
        for x in np.linspace(-60, 60, 5):
            for y in np.linspace(-60, 60, 5):
                for z in (0.0, 25.0):
                    R, t = look_at_pose(middle, R0 @ np.array([x, y, z]) + t0, tuple(rng.uniform(-20, 20, 2)),
                                        rng.uniform(-30, 30), obj[:, :2].mean(axis=0))
                    if all(seen(c, obj @ R.T + t) for c in cams):
                        shared.append((R, t))
    il, ir = ([corners(c, R, t) for R, t in shared] for c in cams)
    rms, K1, d1, K2, d2, R, T, _, _, _ = _calibrate_pair([obj] * len(shared), il, ir, size, size, lens, 0,
                                                         tuple(singles))
    est = [Camera(K=K1, dist=d1, image_size=size, model=lens),
           Camera(K=K2, dist=d2, R=R, t=T, image_size=size, model=lens)]
    a, b = np.meshgrid(np.linspace(-200, 200, 81), np.linspace(-150, 150, 61))
    X = np.vstack([(np.column_stack([a.ravel(), b.ravel(), np.full(a.size, z)])) @ R0.T + t0 for z in (0.0, 20.0)])
    uv = [c.project(X) for c in cams]
    both = np.all([np.all((q >= 0) & (q <= [w - 1, h - 1]), axis=1) for q in uv], axis=0)
    Xe, _ = triangulate(est, [q[both] for q in uv])
    err = np.linalg.norm(Xe - X[both], axis=1)
    Xt, _ = triangulate(cams, [q[both] for q in uv])
    exact = float(np.max(np.linalg.norm(Xt - X[both], axis=1)))
    return float(np.sqrt(np.mean(err ** 2))), float(err.max()), exact, len(shared)


def main(lenses: list[str]) -> None:
    for lens in lenses:
        for noise, repeats in ((0.0, 1), (0.005, 1), (0.01, 1), (0.02, 1), (0.02, 2), (0.02, 4)):
            rms, mx, exact, n = measure(lens, noise, repeats)
            print(f"{lens:8s} noise {noise:.3f} px, {n:3d} shared views: triangulation rms {rms:.4f} mm, "
                  f"max {mx:.4f} mm; true cameras {exact:.1e} mm", flush=True)


if __name__ == "__main__":
    main(sys.argv[1:] or ["fisheye", "rational"])
