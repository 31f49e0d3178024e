"""Whole-process 2-D DIC: `pcstrain dic` against an OpenCV LK script, each started as a process.

    python benchmarks/bench_dic_process.py [--size 1024] [--step 4] [--runs 5]
    python benchmarks/bench_dic_process.py --memory [--big 10240] [--roi 300]

Default: a speckle pair (shift 0.37, -0.21 px) written as PNG, then `pcstrain dic`
(subset 31 at the given step) and a script reading the same files and running
OpenCV's pyramidal LK on the same grid, run in turn; prints the median wall time,
points/s of each, their ratio (target >= 0.33), and the fixed per-image cost: a run
on a ROI of a few subsets less the start-up of `python -c "import pcstrain.cli"` (target
<= 0.4 s at 1024x1024), and numba's own per-process floor (a process calling one trivial
cached kernel, less one importing numpy alone) with the cost of each further kernel and of
the garbage collections at the interpreter's exit. Run
it twice: the first run may compile numba's cache.

``--memory``: a big x big image with a roi x roi ROI; prints the peak RSS and time
of `pcstrain dic` (target <= 300 MB at 10240 / 300), split at numba's import: the
peak while decoding, and after it the baseline of every run (pcstrain's imports and
numba's start-up) and the rest; and what the run holds at its exit.
"""
from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np

from pcstrain.synth.speckle import Speckle, render_speckle

LK_SCRIPT = """
import sys, cv2, numpy as np
a = cv2.imread(sys.argv[1], cv2.IMREAD_GRAYSCALE); b = cv2.imread(sys.argv[2], cv2.IMREAD_GRAYSCALE)
subset, step = int(sys.argv[3]), int(sys.argv[4]); lo = subset // 2 + 4
ys, xs = np.mgrid[lo:a.shape[0] - lo:step, lo:a.shape[1] - lo:step]
pts = np.column_stack([xs.ravel(), ys.ravel()]).astype(np.float32).reshape(-1, 1, 2)
crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-4)
nxt, st, _ = cv2.calcOpticalFlowPyrLK(a, b, pts, None, winSize=(subset, subset), maxLevel=2, criteria=crit)
d = (nxt - pts).reshape(-1, 2)
np.savetxt(sys.argv[5], np.column_stack([pts.reshape(-1, 2), d, st.ravel()]), delimiter=",", fmt="%.6g",
           header="x,y,u,v,valid", comments="")
"""


def _run(cmd: list[str]) -> tuple[float, float, int]:
    """Wall seconds, CPU seconds (user + system) and peak RSS (MB) of one process."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    err = proc.stderr.read().decode()
    proc.stderr.close()
    if os.waitstatus_to_exitcode(status) != 0:
        raise SystemExit(f"{' '.join(cmd[:4])} ... failed: {err.strip()}")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss // 1024


def _pcstrain(*args: str) -> list[str]:
    return [sys.executable, "-m", "pcstrain", "--quiet", "dic", *args]


#: numba's own per-process floor: a module of ``n`` trivial cached kernels, imported and each called once.
KERNELS = """
import numba
{}
"""
KERNEL = "@numba.njit(cache=True)\ndef k{0}(x):\n    return x + {0}.0\n"


def _floor(tmp: str, n: int, freeze: bool = False) -> list[str]:
    """The command of a process that imports numpy and numba and calls ``n`` trivial cached kernels;
    ``freeze``: then ``gc.freeze()``, so the interpreter's final collections skip numba's objects."""
    folder = f"{tmp}/floor{n}"
    os.makedirs(folder, exist_ok=True)
    with open(f"{folder}/kernels{n}.py", "w") as f:
        f.write(KERNELS.format("".join(KERNEL.format(k) for k in range(n))))
    calls = "; ".join(f"m.k{k}(1.0)" for k in range(n)) + ("; import gc; gc.freeze()" if freeze else "")
    return [sys.executable, "-c", f"import sys; sys.path.insert(0, {folder!r}); import numpy; import kernels{n} as m; "
            + calls]


def speed(size: int, step: int, subset: int, runs: int) -> None:
    sp = Speckle.random(size, size, radius=1.5, density=0.5, seed=1)
    with tempfile.TemporaryDirectory() as tmp:
        ref, cur = f"{tmp}/ref.png", f"{tmp}/cur.png"
        cv2.imwrite(ref, render_speckle(sp, size, size, noise=1.0, rng=np.random.default_rng(0)))
        cv2.imwrite(cur, render_speckle(sp, size, size, lambda x, y: (x - 0.37, y + 0.21), noise=1.0,
                                        rng=np.random.default_rng(1)))
        lk = [sys.executable, "-c", LK_SCRIPT, ref, cur, str(subset), str(step), f"{tmp}/lk.csv"]
        dic = _pcstrain(ref, cur, "-o", f"{tmp}/dic.csv", "--subset", str(subset), "--step", str(step))
        c, h = size // 2, subset // 2
        one = _pcstrain(ref, cur, "-o", f"{tmp}/one.csv", "--subset", str(subset), "--step", str(step),
                        "--roi", f"{c - h},{c - h},{c + h + step},{c + h + step}")  # a few subsets
        start = [sys.executable, "-c", "import pcstrain.cli"]
        floor1, floor6 = _floor(tmp, 1), _floor(tmp, 6)  # the DIC loads 6 kernels
        numpy_only = [sys.executable, "-c", "import numpy"]
        for cmd in (dic, floor1, floor6):  # numba's cache, the OS's file cache
            _run(cmd)
        cmds = {"dic": dic, "lk": lk, "one": one, "start": start, "floor1": floor1, "floor6": floor6,
                "frozen1": _floor(tmp, 1, freeze=True), "numpy": numpy_only}
        times: dict[str, list[float]] = {name: [] for name in cmds}
        cpu: dict[str, list[float]] = {name: [] for name in cmds}
        for _ in range(runs):  # in turn, so drifts in the machine's load hit both alike
            for name, cmd in cmds.items():
                wall, seconds, _ = _run(cmd)
                times[name].append(wall)
                cpu[name].append(seconds)
        n_dic = sum(1 for _ in open(f"{tmp}/dic.csv")) - 1
        n_lk = sum(1 for _ in open(f"{tmp}/lk.csv")) - 1
    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"{size}x{size} PNG pair, subset {subset}, step {step}; median of {runs} runs each, whole processes")
    print(f"pcstrain dic : {n_dic} points in {med['dic']:.2f} s = {n_dic / med['dic']:8.0f} points/s")
    print(f"OpenCV LK    : {n_lk} points in {med['lk']:.2f} s = {n_lk / med['lk']:8.0f} points/s")
    print(f"ratio pcstrain / LK points/s: {(n_dic / med['dic']) / (n_lk / med['lk']):.3f} (target >= 0.33)")
    print(f"fixed per-image cost: {med['one'] - med['start']:.2f} s (few-subset run {med['one']:.2f} s less "
          f"start-up {med['start']:.2f} s; target <= 0.4 s)")
    c = {k: statistics.median(v) for k, v in cpu.items()}
    floor = med["floor1"] - med["numpy"]
    print(f"numba's per-process floor: {floor:.2f} s wall, {c['floor1'] - c['numpy']:.2f} s CPU (import numba, "
          f"one trivial cached kernel; a process importing numpy alone subtracted); each further kernel "
          f"{(c['floor6'] - c['floor1']) / 5 * 1e3:.0f} ms CPU; of the floor, the interpreter's final collections "
          f"{c['floor1'] - c['frozen1']:.2f} s CPU (which `pcstrain` skips with gc.freeze())")
    print(f"fixed per-image cost less numba's floor: {med['one'] - med['start'] - floor:.2f} s wall; in CPU seconds "
          f"{c['one'] - c['start']:.2f} less {c['floor1'] - c['numpy']:.2f}")


#: Runs a command's Python code and prints its own peak RSS (VmHWM, kB) last: the peak of this
#: program alone. A child's ru_maxrss also holds its parent's peak at the fork (Linux keeps it over exec).
#: Also the peak before numba's import (then reset, so VmHWM is the peak from numba's start on); with
#: SAMPLE set, the largest RSS sampled every 10 ms from then on, split into anonymous, file-backed
#: and, of these, the resident pages of mapped images (deleted temporary files).
PEAK = """
import atexit, os, runpy, sys, threading, time
def status(key):
    return int(open("/proc/self/status").read().split(key + ":")[1].split()[0])
def mapped():
    name, kb = "", 0
    for line in open("/proc/self/smaps"):
        parts = line.split()
        if "-" in parts[0] and len(parts) >= 5:
            name = line
        elif parts[0] == "Rss:" and "(deleted)" in name:
            kb += int(parts[1])
    return kb
def sample():
    while True:
        now = {"RSS": status("VmRSS"), "ANON": status("RssAnon"), "FILE": status("RssFile"), "MAPPED": mapped()}
        if now["RSS"] > most.get("RSS", 0):
            most.update(now)
        time.sleep(0.01)
def numba_starts(event, args):
    if event == "import" and args[0] == "numba" and "numba" not in sys.modules and not seen:
        seen.append(status("VmHWM"))
        with open("/proc/self/clear_refs", "w") as f:  # 5: reset the peak to the present RSS
            f.write("5")
        if os.environ.get("SAMPLE"):
            threading.Thread(target=sample, daemon=True).start()
def report():
    print("PRE", seen[0] if seen else 0, *(f"{k} {v}" for k, v in most.items()), "VmHWM", status("VmHWM"),
          file=sys.stderr)
seen, most = [], {}
sys.addaudithook(numba_starts)
atexit.register(report)
if sys.argv[1] == "-m":
    sys.argv = [sys.argv[2]] + sys.argv[3:]
    runpy.run_module(sys.argv[0], run_name="__main__")
else:
    exec(sys.argv[1])
"""

IMAGES = """
import sys, cv2, numpy as np
from pcstrain.synth.speckle import Speckle, render_speckle
big, folder = int(sys.argv[1]), sys.argv[2]
tile = render_speckle(Speckle.random(1024, 1024, radius=1.5, density=0.5, seed=1), 1024, 1024,
                      rng=np.random.default_rng(0)).astype(np.uint8)
reps = -(-big // 1024)
ref = np.tile(tile, (reps, reps))[:big, :big]
cv2.imwrite(f"{folder}/ref.png", ref)
cv2.imwrite(f"{folder}/cur.png", np.roll(ref, (1, 2), axis=(0, 1)))
"""


def _own_peak(*args: str, sample: bool = False) -> tuple[float, dict[str, int]]:
    """Wall seconds and the process's own memory figures (MB; see ``PEAK``) of ``python -m ...`` or
    ``python -c CODE``: its peak ``VmHWM`` from numba's import on, the peak before it ``PRE`` and, with
    ``sample``, the largest sampled RSS ``RSS`` and its parts ``ANON``, ``FILE`` and ``MAPPED``."""
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", PEAK, *args], capture_output=True, text=True,
                         env=dict(os.environ, SAMPLE="1" if sample else ""))
    if out.returncode:
        raise SystemExit(f"{' '.join(args[:3])} ... failed: {out.stderr.strip()}")
    words = out.stderr.split("PRE")[-1].split()
    return time.perf_counter() - t0, {"PRE": int(words[0]) // 1024,
                                      **{k: int(v) // 1024 for k, v in zip(words[1::2], words[2::2])}}


def memory(big: int, roi: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        # Written by another process: this one stays small (its peak would count in its children's ru_maxrss).
        subprocess.run([sys.executable, "-c", IMAGES, str(big), tmp], check=True, capture_output=True)
        c = big // 2
        cmd = ["-m", "pcstrain", "--quiet", "dic", f"{tmp}/ref.png", f"{tmp}/cur.png", "-o", f"{tmp}/o.csv",
               "--roi", f"{c - roi // 2},{c - roi // 2},{c + roi // 2 - 1},{c + roi // 2 - 1}"]
        _own_peak(*cmd)
        wall, run = _own_peak(*cmd)
        _, parts = _own_peak(*cmd, sample=True)  # timed without the sampling
        # The fixed part: pcstrain's imports and numba's start-up (its first cached call).
        _, base = _own_peak("import pcstrain.cli, pcstrain.dic.engine, pcstrain.io.images\n"
                            "from pcstrain.dic.interpolation import BSplineImage\n"
                            "import numpy as np; BSplineImage.from_image(np.ones((8, 8)))\n"
                            "import time; time.sleep(0.05)", sample=True)
        n = sum(1 for _ in open(f"{tmp}/o.csv")) - 1
    peak = max(run["PRE"], run["VmHWM"])
    print(f"{big}x{big} PNG pair, {roi}x{roi} ROI: {n} points in {wall:.1f} s, peak RSS {peak} MB "
          f"(target <= 300 MB); one {big}x{big} 8-bit image {big * big / 2**20:.0f} MB")
    print(f"  before numba's import (decoding): peak {run['PRE']} MB")
    print(f"  from numba's import on: peak {run['VmHWM']} MB = baseline (imports, numba's start-up) {base['VmHWM']} MB"
          f" + the rest {run['VmHWM'] - base['VmHWM']} MB")
    print(f"  its largest sample {parts['RSS']} MB: anonymous {parts['ANON']} MB (the baseline's {base['ANON']}), "
          f"file-backed {parts['FILE']} MB (the baseline's {base['FILE']}), of it the mapped images' pages "
          f"{parts['MAPPED']} MB")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=1024)
    ap.add_argument("--step", type=int, default=4)
    ap.add_argument("--subset", type=int, default=31)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--memory", action="store_true", help="peak memory of a small ROI in a big image")
    ap.add_argument("--big", type=int, default=10240)
    ap.add_argument("--roi", type=int, default=300)
    args = ap.parse_args()
    if args.memory:
        memory(args.big, args.roi)
    else:
        speed(args.size, args.step, args.subset, args.runs)


if __name__ == "__main__":
    main()
