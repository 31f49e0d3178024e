"""Each frame's output pieces (points.csv rows, VTP, PLY, series.h5 chunks) are made with the frame on its
dask worker and saved with it: a rerun gives the same files byte for byte whether its frames were resumed
(with or without pieces) or redone in this process."""
import os
import pickle
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

import pcstrain

from pcstrain.dic.engine import DICSettings
from pcstrain.pipeline.frames import FramePieces, FrameStore
from pcstrain.synth.render import Plane, render
from pcstrain.synth.rigs import layout_rig
from pcstrain.synth.speckle import Speckle

SETTINGS = DICSettings(subset=21, step=12)


@pytest.fixture(scope="module")
def series(tmp_path_factory):
    """A quarter-size rig looking at a speckled plane moving 0.1 mm per frame, and one full run of it on
    two dask workers."""
    folder = tmp_path_factory.mktemp("pieces")
    rig, R0, t0 = layout_rig(350.0, np.sqrt(230.0 ** 2 - 175.0 ** 2), np.radians(59.0), 450.0, (256, 192))
    speckle = Speckle.random(120, 100, radius=1.2, density=0.5, seed=5)
    rng = np.random.default_rng(0)
    frames = []
    for k in range(5):
        plane = Plane(R0, R0 @ np.array([-60.0 + 0.1 * k, -50.0, 0.0]) + t0)
        frames.append([folder / f"{name}_{k}.png" for name in rig.cameras])
        for path, cam in zip(frames[-1], rig.cameras.values()):
            cv2.imwrite(str(path), render(cam, plane, speckle.evaluate, rng=rng, supersample=2))
    _reconstruct_in_own_process(folder / "warm.pkl", rig, frames, folder / "warm", SETTINGS, None, 2)  # numba's cache
    _reconstruct_in_own_process(folder / "full.pkl", rig, frames, folder / "full", SETTINGS, None, 2)
    return rig, frames, folder / "full"


def _reconstruct_in_own_process(job, *args):
    """``reconstruct_series(*args)`` in a new process, as a user's run and rerun are.

    Every run of these tests then loads numba's kernels from its cache, as the dask workers do:
    freshly compiled code (in a process that compiled a kernel itself) can differ from the cached
    code in the last bits (numba/numba#10617; 1e-13 mm here), which byte-for-byte comparisons see.
    """
    with open(job, "wb") as fh:
        pickle.dump(args, fh)
    subprocess.run([sys.executable, "-c", "import pickle, sys; from pcstrain.pipeline.run import reconstruct_series; "
                    "reconstruct_series(*pickle.load(open(sys.argv[1], 'rb')))", str(job)],
                   check=True, env={**os.environ, "PYTHONPATH": str(Path(pcstrain.__file__).parents[1])})


def _outputs(outdir):
    """Every output file but the frames' own result files, by name."""
    return {str(p.relative_to(outdir)): p.read_bytes() for p in sorted(outdir.rglob("*"))
            if p.is_file() and p.suffix != ".npz" and p.name != ".pcstrain.lock"}


def _rewrite(path, **change):
    """Frame file ``path`` again, with the arrays of ``change`` replaced (None: left out)."""
    with np.load(path) as z:
        arrays = {name: z[name] for name in z.files}
    arrays.update(change)
    np.savez(path, **{name: a for name, a in arrays.items() if a is not None})


def test_rerun_gives_the_same_files_whether_frames_were_resumed_or_redone(series, tmp_path):
    rig, frames, full = series
    want = _outputs(full)
    assert {"points.csv", "points.pvd", "series.h5", "frames/frame_00004.vtp", "frames/frame_00004.ply"} <= set(want)
    part = tmp_path / "part"
    shutil.copytree(full, part)
    store = FrameStore(part)
    store.path(1).unlink()  # redone
    # Saved without pieces (as before they were saved), and with pieces of an older format: both made again.
    _rewrite(store.path(2), **{f"piece_{n}": None for n in ("csv", "vtp", "ply")}, pieces_format=None)
    junk = np.frombuffer(b"not this frame's output", np.uint8)
    _rewrite(store.path(3), piece_csv=junk, piece_vtp=junk, piece_ply=junk,
             pieces_format=np.array(FramePieces.FORMAT - 1))
    for name in want:
        (part / name).unlink()
    _reconstruct_in_own_process(tmp_path / "job.pkl", rig, frames, part, SETTINGS)
    got = _outputs(part)
    assert sorted(got) == sorted(want)
    assert [name for name in want if got[name] != want[name]] == []
    assert store.pieces(3, _inputs(rig, frames, part)[3]) is None  # the rerun redid no frame: 3 stays as it was


def test_pieces_saved_with_the_frame_are_the_files(series):
    rig, frames, full = series
    store = FrameStore(full)
    inputs = _inputs(rig, frames, full)
    # Frames 1.. came from the workers with their pieces; frame 0, made in this process, has its pieces made last.
    assert store.pieces(0, inputs[0]) is None
    rows = b"".join(store.pieces(k, inputs[k]).csv for k in range(1, len(frames)))
    first, _, rest = (full / "points.csv").read_bytes().partition(b"\n")[2].partition(b"\n1,")
    assert b"\n1," + rest == b"\n" + rows and all(line.startswith(b"0,") for line in first.split(b"\n"))
    assert store.pieces(2, inputs[2]).vtp == store.path(2, ".vtp").read_bytes()
    assert store.pieces(2, inputs[2]).ply == store.path(2, ".ply").read_bytes()
    other = dict(inputs[2], images="another image")
    assert store.pieces(2, other) is None  # never the pieces of other inputs


def _inputs(rig, frames, outdir):
    from pcstrain.pipeline.frames import RunSettings, frame_inputs

    return frame_inputs(RunSettings(rig, frames, outdir, SETTINGS))
