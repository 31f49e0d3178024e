"""Throughput of the camera model: projection and back-projection (undistortion) per second.

    python benchmarks/bench_camera.py
"""
from __future__ import annotations

import time

import cv2
import numpy as np

from pcstrain.camera.model import Camera


def _best(fn, repeat=5):
    fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    n = 1_000_000
    rng = np.random.default_rng(0)
    cam = Camera(K=[[2400, 0, 640], [0, 2400, 512], [0, 0, 1]], dist=[-0.2, 0.1, 1e-3, -1e-3, 0.01],
                 R=cv2.Rodrigues(np.array([0.1, -0.2, 0.05]))[0], t=[5, -3, 450], image_size=(1280, 1024))
    X = rng.uniform([-60, -50, -30], [60, 50, 30], (n, 3))
    uv = cam.project(X)
    rvec = cv2.Rodrigues(cam.R)[0]
    t_proj = _best(lambda: cam.project(X))
    t_cv = _best(lambda: cv2.projectPoints(X, rvec, cam.t, cam.K, cam.dist))
    t_rays = _best(lambda: cam.rays(uv))
    t_cvu = _best(lambda: cv2.undistortPoints(uv.reshape(-1, 1, 2), cam.K, cam.dist))
    o, d = cam.rays(uv)
    err = np.abs(cam.project(o + d * np.linalg.norm(X - o, axis=1)[:, None]) - uv).max()
    print(f"project        {n / t_proj / 1e6:6.1f} M points/s   (cv2.projectPoints {n / t_cv / 1e6:6.1f} M/s)")
    print(f"back-project   {n / t_rays / 1e6:6.1f} M points/s   (cv2.undistortPoints {n / t_cvu / 1e6:6.1f} M/s)")
    print(f"round trip max error {err:.2e} px")


if __name__ == "__main__":
    main()
