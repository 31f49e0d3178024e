"""Stereo reconstruction speed and memory.

Speed: one frame of two 1280 x 1024 images with ~10,000 points (split into the 2-D
matches and the stereo side: rays, refraction, triangulation), and frames per minute
over a series of N and 2N frames with 1 and 2 workers, every worker on one numba thread (so
the ratio shows how frames scale with processes, not with numba's threads): over the whole
series, and in the steady state: the rate at which the 2N-frame run saves frames once every
worker has done its first two (without frame 0, the cluster's start-up and the outputs written
at the end), and the slope from N to 2N frames. The workers make each frame's output pieces with
the frame, one process makes them at the end: the steady state of one process counts the time
its pieces took per frame, so that both count the same work.

Memory (``--memory``): peak RSS of ``reconstruct_series`` on 2 MP (1600 x 1200) frames,
each run in a fresh process, for a short and a long series: the peak must not grow
with the frame count.

    python benchmarks/bench_reconstruct.py [--frames 20] [--memory]
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from pcstrain.dic.engine import DICSettings
from pcstrain.io.calibration import save_rig
from pcstrain.stereo.reconstruct import StereoReconstructor
from pcstrain.pipeline.run import reconstruct_series
from pcstrain.synth.render import Plane, render
from pcstrain.synth.rigs import layout_rig
from pcstrain.synth.speckle import Speckle


def scene(size: tuple[int, int], f_px: float, supersample: int = 2):
    rig, R0, t0 = layout_rig(150.0, 300.0, np.radians(14.0), f_px, size)
    speckle = Speckle.random(200, 160, radius=0.2 * 2400.0 / f_px, density=0.5, seed=1)
    plane = Plane(R0, R0 @ np.array([-100.0, -80.0, 0.0]) + t0)
    rng = np.random.default_rng(0)

    def images(e: float) -> list[np.ndarray]:
        pat = lambda a, b: speckle.evaluate(a / (1 + e), b)  # noqa: E731
        return [render(c, plane, pat, rng=rng, supersample=supersample).astype(float) for c in rig.cameras.values()]

    return rig, images


def write_series(folder: Path, images, n_frames: int, distinct: int | None = None) -> list[list[Path]]:
    """n_frames image pairs; with ``distinct``, that many are rendered and the rest are hard links to them,
    frame 0's left out (a copy of the reference frame is not a typical frame: it loses most points)."""
    frames = []
    for k in range(n_frames):
        paths = [folder / f"{name}_{k:04d}.png" for name in ("left", "right")]
        if distinct is None or k < distinct:
            for p, img in zip(paths, images(0.0005 * k)):
                cv2.imwrite(str(p), img)
        else:
            for p, src in zip(paths, frames[1 + (k - 1) % (distinct - 1)]):
                os.link(src, p)
        frames.append(paths)
    return frames


def speed(n_frames: int) -> None:
    import numba

    rig, images = scene((1280, 1024), 2400.0)
    t = time.perf_counter()
    recon = StereoReconstructor(rig, images(0.0), DICSettings(step=10))
    t_prep = time.perf_counter() - t
    frame_images = images(0.005)
    recon.frame(frame_images)

    import pcstrain.dic.engine as engine
    import pcstrain.pipeline.run as run
    import pcstrain.stereo.reconstruct as rc

    spent = {"stereo": 0.0, "coefficients": 0.0, "outputs": 0.0, "pieces": 0.0}

    def timer(owner, name: str, key: str):
        """Wrap owner.name to add its wall time to spent[key]; returns the original."""
        original = getattr(owner, name)

        def timed(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                spent[key] += time.perf_counter() - t0

        setattr(owner, name, timed)
        return original

    originals = [(rc.StereoReconstructor, "_assemble", timer(rc.StereoReconstructor, "_assemble", "stereo")),
                 (engine._Current, "cover", timer(engine._Current, "cover", "coefficients"))]
    t, c = time.perf_counter(), time.process_time()
    f, _ = recon.frame(frame_images)
    t_frame, c_frame = time.perf_counter() - t, time.process_time() - c
    for owner, name, original in originals:
        setattr(owner, name, original)
    print(f"frame 0 (stereo, with SIFT seeds): {t_prep:.2f} s; one frame: {int(f.valid.sum())} points in "
          f"{t_frame:.2f} s wall, {c_frame:.2f} s CPU, {numba.get_num_threads()} numba threads (target <= 0.4 s for "
          f"~10,000): 2-D matches {t_frame - spent['stereo']:.2f} s (of it the current images' prefilter and "
          f"B-spline coefficients {spent['coefficients']:.2f} s), rays + triangulation {spent['stereo']:.3f} s")
    write_outputs = timer(run, "write_outputs", "outputs")
    frame_pieces = timer(run, "frame_pieces", "pieces")  # the pieces made in this process (not the workers')
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        frames = write_series(tmp, images, 2 * n_frames, distinct=n_frames)
        seconds, cpu, done, pieces = {}, {}, {}, {}
        # One thread per worker, also for the single in-process worker (dask's take their share of the cores).
        numba.set_num_threads(1)
        cv2.setNumThreads(1)
        for workers in (1, 2):
            for n in (n_frames, 2 * n_frames):
                t, c, a = time.perf_counter(), time.process_time(), _all_cpu()
                spent["outputs"] = spent["pieces"] = 0.0
                stamps = done[workers, n] = []  # when each frame after frame 0 was saved
                reconstruct_series(rig, frames[:n], tmp / f"out{workers}_{n}", DICSettings(step=10), workers=workers,
                                   progress=lambda k, total, stamps=stamps: stamps.append(time.perf_counter()))
                seconds[workers, n] = dt = time.perf_counter() - t
                cpu[workers, n] = _all_cpu() - a
                pieces[workers, n] = spent["pieces"]
                print(f"{n} frames with {workers} worker(s), one numba thread each: {dt:.1f} s = {60 * n / dt:.0f} "
                      f"frames/min, {cpu[workers, n]:.1f} s CPU over all processes ({time.process_time() - c:.1f} s "
                      f"in this one; of it writing the outputs {spent['outputs']:.1f} s, of that making frames' "
                      f"pieces {spent['pieces']:.1f} s)")
        run.write_outputs, run.frame_pieces = write_outputs, frame_pieces
        whole = {n: seconds[1, n] / seconds[2, n] for n in (n_frames, 2 * n_frames)}
        # The slope from N to 2N frames: frame 0, the cluster's start and other fixed costs cancel (but two
        # whole runs' noise adds up in it).
        steady = {w: 60 * n_frames / (seconds[w, 2 * n_frames] - seconds[w, n_frames]) for w in (1, 2)}
        # The rate at which frames are saved once every worker has done its first two (its start-up paid),
        # in the 2N-frame run: the steady state of one run, free of frame 0, the cluster's start and the end.
        # Each frame's pieces made in this process at the end (all of one process's, frame 0's of the workers'
        # run) are counted in its frame's time, as the workers count theirs.
        rate, own = {}, {}
        for w in (1, 2):
            t = done[w, 2 * n_frames][2 * w - 1:]
            own[w] = (pieces[1, 2 * n_frames] - pieces[2, 2 * n_frames]) / (2 * n_frames - 1) if w == 1 else 0.0
            rate[w] = 60 / ((t[-1] - t[0]) / (len(t) - 1) + own[w])
        print(f"2 workers / 1 worker over the whole series: {whole[n_frames]:.2f}x ({n_frames} frames), "
              f"{whole[2 * n_frames]:.2f}x ({2 * n_frames} frames)")
        print(f"slope from {n_frames} to {2 * n_frames} frames: {steady[1]:.0f} and {steady[2]:.0f} frames/min, "
              f"{steady[2] / steady[1]:.2f}x")
        print(f"steady state (frames saved per minute after each worker's first two, with their pieces: one "
              f"process's {own[1]:.2f} s per frame, made at the end; {2 * n_frames} frames): "
              f"{rate[1]:.0f} and {rate[2]:.0f} frames/min, 2 workers / 1 worker {rate[2] / rate[1]:.2f}x "
              f"(target >= 1.7x on 2 cores; {os.cpu_count()} cores here)")
        # On a loaded machine the wall times say little; the CPU a steady frame costs over all processes
        # bounds what 2 otherwise idle cores give (both busy, nothing waiting on the client).
        per = {w: (cpu[w, 2 * n_frames] - cpu[w, n_frames]) / n_frames for w in (1, 2)}
        print(f"steady-state CPU per frame over all processes: {per[1]:.2f} s with 1 worker, {per[2]:.2f} s with 2; "
              f"on 2 idle cores at most {2 * per[1] / per[2]:.2f}x")


def _all_cpu() -> float:
    """CPU seconds of this process and of its finished children (the dask workers of a run that has ended)."""
    import resource

    return sum(u.ru_utime + u.ru_stime for u in map(resource.getrusage, (resource.RUSAGE_SELF,
                                                                         resource.RUSAGE_CHILDREN)))


def _child(folder: str, n_frames: int) -> None:
    """In a fresh process: reconstruct the first n_frames of the folder and print the peak RSS (MB)."""
    from pcstrain.io.calibration import load_rig

    folder = Path(folder)
    rig = load_rig(folder / "calibration.json")
    frames = [[folder / f"{name}_{k:04d}.png" for name in ("left", "right")] for k in range(n_frames)]
    with tempfile.TemporaryDirectory() as out:
        reconstruct_series(rig, frames, Path(out), DICSettings(step=10))
    # VmHWM: this program's own peak (ru_maxrss would also hold the parent's, as at the fork).
    print(int(Path("/proc/self/status").read_text().split("VmHWM:")[1].split()[0]) / 1024.0)


def memory(long: int) -> None:
    rig, images = scene((1600, 1200), 2400.0 * 1600 / 1280, supersample=1)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        save_rig(rig, tmp / "calibration.json")
        write_series(tmp, images, long, distinct=4)
        peaks = {}
        for n in (5, long):
            t = time.perf_counter()
            out = subprocess.run([sys.executable, __file__, "--child", str(tmp), str(n)], capture_output=True,
                                 text=True, check=True)
            peaks[n] = float(out.stdout.split()[-1])
            print(f"2 MP frames, {n} frames: peak RSS {peaks[n]:.0f} MB in {time.perf_counter() - t:.0f} s "
                  f"(target <= 500 MB whatever the frame count)")
        print(f"peak growth from {5} to {long} frames: {peaks[long] - peaks[5]:+.0f} MB")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=20, help="N: series of N and 2N frames")
    ap.add_argument("--memory", action="store_true", help="peak RSS on 2 MP frames instead of speed")
    ap.add_argument("--long", type=int, default=60, help="frames of the long series of --memory")
    ap.add_argument("--child", nargs=2, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        _child(args.child[0], int(args.child[1]))
    elif args.memory:
        memory(args.long)
    else:
        speed(args.frames)


if __name__ == "__main__":
    main()
