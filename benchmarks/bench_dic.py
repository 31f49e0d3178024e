"""2-D DIC throughput and accuracy on a 2048 x 2048 analytic speckle pair, beside OpenCV's
pyramidal Lucas-Kanade (translation-only windows, the way py3dic uses it).

    python benchmarks/bench_dic.py [--size 2048] [--step 10] [--subset 31]

Prints points per second (wall, and per CPU second of all threads) for first- and
second-order IC-GN, with the bias and scatter of the recovered shift (0.37, -0.21) px and
of a 1 % stretch, and the targets as ratios against OpenCV LK timed in turn with them in
the same run (first order >= 30,000 points/s and second order >= 15,000 on a quiet 2-core
machine where LK gives ~90,000: ratios >= 0.33 and >= 0.17). On a loaded machine (it
prints the load average) the CPU-time ratio is the steadier figure.
``--peers`` also installs other Python DIC packages into benchmarks/.peers and runs
them on a 1024 x 1024 pair with the same subset and step, side by side (minutes).
"""
from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import cv2
import numba
import numpy as np

from pcstrain.dic.engine import DICSettings, correlate
from pcstrain.synth.speckle import Speckle, render_speckle


#: Targets (points/s, 2048x2048, 2 cores) and LK's own figure on a quiet machine of that kind.
TARGET = {1: 30_000, 2: 15_000}
LK_QUIET = 90_600


def _best_of(fn, repeat: int = 3):
    fn()  # compile / warm caches
    best, out = np.inf, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _best_of_pair(fa, fb, repeat: int = 3):
    """Best wall and best CPU (all threads) seconds and the last result of each of two functions,
    run in turn after one warm-up each: ((wall, cpu, out) of fa, (wall, cpu, out) of fb)."""
    fa(), fb()
    wall, cpu, out = [np.inf, np.inf], [np.inf, np.inf], [None, None]
    for _ in range(repeat):
        for k, fn in enumerate((fa, fb)):
            t0, c0 = time.perf_counter(), time.process_time()
            out[k] = fn()
            wall[k] = min(wall[k], time.perf_counter() - t0)
            cpu[k] = min(cpu[k], time.process_time() - c0)
    return (wall[0], cpu[0], out[0]), (wall[1], cpu[1], out[1])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=2048)
    ap.add_argument("--step", type=int, default=10)
    ap.add_argument("--subset", type=int, default=31)
    ap.add_argument("--peers", action="store_true", help="also install and run other Python DIC packages (slow)")
    args = ap.parse_args()
    n = args.size
    cores = numba.get_num_threads()
    sp = Speckle.random(n, n, radius=1.5, density=0.5, seed=1)
    ref = render_speckle(sp, n, n, noise=1.0, rng=np.random.default_rng(0)).astype(float)
    u0, v0 = 0.37, -0.21
    cur = render_speckle(sp, n, n, lambda x, y: (x - u0, y - v0), noise=1.0, rng=np.random.default_rng(1)).astype(float)
    print(f"{n}x{n} speckle, subset {args.subset}, step {args.step}, {cores} threads (machine has {os.cpu_count()} cores)")
    # OpenCV pyramidal LK on the same points and window, timed in turn with each pcstrain run
    # (A B A B ...) so that a loaded machine's drift hits both alike; best of each.
    pts = np.ascontiguousarray(correlate(ref, cur, DICSettings(subset=args.subset, step=args.step)).centres,
                               np.float32).reshape(-1, 1, 2)
    a, b = ref.astype(np.uint8), cur.astype(np.uint8)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-4)

    def lk():
        return cv2.calcOpticalFlowPyrLK(a, b, pts, None, winSize=(args.subset, args.subset), maxLevel=2, criteria=crit)

    rates, cpu_rates, lk_dt, lk_cpu = {}, {}, np.inf, np.inf
    for order in (1, 2):
        settings = DICSettings(subset=args.subset, step=args.step, order=order)
        (dt, cpu, res), (dt_lk, cpu_lk, (nxt, st, _)) = _best_of_pair(lambda: correlate(ref, cur, settings), lk)
        lk_dt, lk_cpu = min(lk_dt, dt_lk), min(lk_cpu, cpu_lk)
        npts = len(res.u)
        rates[order], cpu_rates[order] = npts / dt, npts / cpu
        print(f"pcstrain IC-GN order {order}: {npts} points in {dt:.2f} s = {npts / dt:8.0f} points/s "
              f"({npts / cpu:7.0f} per CPU second); bias ({np.nanmean(res.u) - u0:+.4f}, {np.nanmean(res.v) - v0:+.4f}) px, "
              f"std ({np.nanstd(res.u):.4f}, {np.nanstd(res.v):.4f}) px")
    d = (nxt - pts).reshape(-1, 2)[st.ravel() == 1]
    lk_rate = len(pts) / lk_dt
    print(f"OpenCV pyramidal LK    : {len(pts)} points in {lk_dt:.2f} s = {lk_rate:8.0f} points/s "
          f"({len(pts) / lk_cpu:7.0f} per CPU second); bias ({d[:, 0].mean() - u0:+.4f}, {d[:, 1].mean() - v0:+.4f}) px, "
          f"std ({d[:, 0].std():.4f}, {d[:, 1].std():.4f}) px, no strain")
    load = os.getloadavg()[0]
    for order, target in ((1, TARGET[1]), (2, TARGET[2])):
        print(f"order {order} / LK: {rates[order] / lk_rate:.3f} wall, {cpu_rates[order] * lk_cpu / len(pts):.3f} CPU "
              f"(target {target / LK_QUIET:.3f}: {target} points/s against LK's ~{LK_QUIET} on a quiet 2-core machine)")
    print(f"load average {load:.1f} on {os.cpu_count()} cores" + (": a loaded machine, the CPU ratio is the steadier"
                                                                  if load > 1.5 * os.cpu_count() else ""))
    settings = DICSettings(subset=args.subset, step=args.step)
    c = n / 2
    cur1 = render_speckle(sp, n, n, lambda x, y: ((x - c) / 1.01 + c, y), noise=1.0, rng=np.random.default_rng(2)).astype(float)
    res = correlate(ref, cur1, settings)
    print(f"1 % stretch: mean exx error {1e6 * (np.nanmean(res.exx) - 0.01):+.1f} microstrain, "
          f"std {1e6 * np.nanstd(res.exx):.0f} microstrain")
    if args.peers:
        _peers(sp, u0, v0, args.subset, 8)  # step 8: AL-DIC takes powers of two only


PEERS = {"sun-dic": "sundic_runner.py", "al-dic": "aldic_runner.py"}


def _peers(sp: Speckle, u0: float, v0: float, subset: int, step: int, n: int = 1024) -> None:
    """Python DIC packages side by side, each installed into benchmarks/.peers (never the project's venv)."""
    import json
    import subprocess
    import sys
    import tempfile

    here = Path(__file__).resolve().parent
    env = here / ".peers"
    py = env / "bin" / "python"
    if not py.exists():
        subprocess.run([sys.executable, "-m", "venv", str(env)], check=True)
    with tempfile.TemporaryDirectory() as tmp:
        ref = render_speckle(sp, n, n, noise=1.0, rng=np.random.default_rng(0))
        cur = render_speckle(sp, n, n, lambda x, y: (x - u0, y - v0), noise=1.0, rng=np.random.default_rng(1))
        cv2.imwrite(f"{tmp}/img_0.png", ref)
        cv2.imwrite(f"{tmp}/img_1.png", cur)
        dt, res = _best_of(lambda: correlate(ref.astype(float), cur.astype(float), DICSettings(subset=subset, step=step)), 1)
        print(f"\n{n}x{n} pair, side by side (peers in {env}):")
        print(f"  pcstrain : {len(res.u) / dt:8.0f} points/s, bias ({np.nanmean(res.u) - u0:+.4f}, {np.nanmean(res.v) - v0:+.4f}) px")
        for name, runner in PEERS.items():
            inst = subprocess.run([str(py), "-m", "pip", "install", "-q", name], capture_output=True, text=True)
            if inst.returncode:
                print(f"  {name:9s}: does not install here ({inst.stderr.strip().splitlines()[-1] if inst.stderr else '?'})")
                continue
            out = subprocess.run([str(py), str(here / "peers" / runner), tmp, str(subset), str(step)],
                                 capture_output=True, text=True, cwd=tmp)
            line = out.stdout.strip().splitlines()[-1] if out.stdout.strip() else ""
            try:
                r = json.loads(line)
            except json.JSONDecodeError:
                print(f"  {name:9s}: failed ({(out.stderr.strip().splitlines() or ['?'])[-1]})")
                continue
            print(f"  {name:9s}: {r['points'] / r['seconds']:8.0f} points/s, bias ({r['mean_u'] - u0:+.4f}, "
                  f"{r['mean_v'] - v0:+.4f}) px, std ({r['std_u']:.4f}, {r['std_v']:.4f}) px")


if __name__ == "__main__":
    main()
