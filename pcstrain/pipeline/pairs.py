"""A 360-degree rig: several stereo pairs round one specimen, each reconstructed on its own, merged.

Each pair is a rig of its two cameras (the first is its reference) and the
calibration's cell, reconstructed by :func:`pcstrain.pipeline.run.run`
into ``OUTDIR/pair_I`` (its own resumable frame files, fingerprinted with that pair's
cameras, so reordering or changing the pairs redoes what they change). All pairs share
the calibration's world frame, so the merged cloud of a frame is the pairs' clouds side
by side: ids are offset per pair to stay unique, and each point keeps its pair's index.
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Callable

import numpy as np

from pcstrain.camera.rig import Rig
from pcstrain.dic.engine import DICSettings
from pcstrain.errors import InputError
from pcstrain._atomic import make_folder
from pcstrain.io.jsonio import write_json
from pcstrain.points import PointSeries
from pcstrain.stereo.reconstruct import StereoFrame
from pcstrain.pipeline.frames import FrameStore, RunSettings, frame_inputs
from pcstrain.pipeline.resume import OutdirLock, inputs_key
from pcstrain.pipeline.run import run, write_outputs


def parse_pairs(text: str, rig: Rig) -> list[tuple[str, str]]:
    """``A:B,C:D`` to camera-name pairs of ``rig``.

    Raises
    ------
    InputError
        On a malformed item, an unknown camera, a pair of one camera or a pair listed twice.
    """
    pairs = []
    for item in text.split(","):
        a, sep, b = item.strip().partition(":")
        if not sep or not a or not b:
            raise InputError(f"`pairs` {text!r}: expected CAMERA:CAMERA[,CAMERA:CAMERA ...], got {item!r}")
        for name in (a, b):
            if name not in rig.cameras:
                raise InputError(f"`pairs`: camera {name!r} is not in the calibration (it has {', '.join(rig.names)})")
        if a == b:
            raise InputError(f"`pairs`: {item!r} pairs camera {a} with itself")
        if {a, b} in [set(p) for p in pairs]:
            raise InputError(f"`pairs`: {a}:{b} is listed twice (its points would be counted twice)")
        pairs.append((a, b))
    return pairs


def pair_rig(rig: Rig, pair: tuple[str, str]) -> Rig:
    """The two cameras of ``pair`` (the first is the reference) with the calibration's cell."""
    return Rig({name: rig.cameras[name] for name in pair}, rms_px=rig.rms_px, cell=rig.cell)


def reconstruct_pairs(rig: Rig, pairs: list[tuple[str, str]], frames: list[list[Path]], outdir: Path,
                      settings: DICSettings = DICSettings(), rois: list[np.ndarray | None] | None = None,
                      workers: int = 1, scheduler: str | None = None,
                      progress: Callable[[int, int], None] | None = None, mode: str = "dic",
                      reference: str = "first") -> tuple[PointSeries, np.ndarray]:
    """Reconstruct each stereo pair on its own and write the merged series to ``outdir``.

    Parameters
    ----------
    rig : Rig
        The calibration holding every camera of ``pairs``, in one world frame.
    pairs : list of (str, str)
        Camera names; each pair's first camera is its reference.
    frames : list of list of Path
        ``frames[k][c]``: camera ``rig.names[c]``'s image of frame ``k``.
    rois : list of (H, W) bool arrays or None, optional
        One per pair, in its reference camera's image.
    settings, workers, scheduler, progress, mode, reference
        As in :func:`pcstrain.pipeline.run.reconstruct_series` (``progress`` counts
        every pair's frames).

    Returns
    -------
    series : PointSeries
        The merged series: pair ``i``'s points follow pair ``i - 1``'s, ids ``0 .. N-1``.
    pair : (N,) int64
        Each point's pair index.

    Raises
    ------
    InputError
        On bad input to any pair's reconstruction, or a pair that matches no point.
    """
    if not pairs:
        raise InputError("`pairs`: give at least one pair of cameras")
    rois = rois if rois is not None else [None] * len(pairs)
    col = {name: c for c, name in enumerate(rig.names)}
    n_steps = (len(frames) - 1) * len(pairs)
    jobs = []
    for i, pair in enumerate(pairs):  # every pair's settings checked before any work
        step = (lambda k, n, i=i: progress(i * (len(frames) - 1) + k, n_steps)) if progress else None
        jobs.append(RunSettings(pair_rig(rig, pair), [[fr[col[a]] for a in pair] for fr in frames],
                                Path(outdir) / f"pair_{i}", settings, rois[i], workers, scheduler, step, mode, reference))
    outdir = Path(outdir)
    make_folder(outdir)
    parts, keys = [], []
    with OutdirLock(outdir):
        FrameStore(outdir).folder.mkdir(exist_ok=True)
        for job in jobs:
            run(job)
            inputs = frame_inputs(job)
            parts.append((job.store, inputs))
            keys.append(inputs_key(inputs[0]))
        merged = _MergedFrames(parts)
        pair = np.concatenate([np.full(len(f.valid), i, dtype=np.int64) for i, f in enumerate(merged.parts(0))])
        pos, valid, zncc = np.full((len(frames), len(pair), 3), np.nan), np.zeros((len(frames), len(pair)), bool), \
            np.full((len(frames), len(pair)), np.nan)
        for k in range(len(frames)):
            f = merged[k]
            pos[k], valid[k], zncc[k] = f.points, f.valid, f.zncc
        series = PointSeries.from_arrays(pos, ids=np.arange(len(pair)), valid=valid, quality=zncc)
        write_outputs(series, merged, rig, outdir, pairs=pairs, pair=pair)
        write_json({"mode": mode, "reference": reference, "pairs": [list(p) for p in pairs],
                    "cameras": rig.names, "cell": rig.cell is not None, "frames": len(frames),
                    "points_per_pair": [int(np.sum(pair == i)) for i in range(len(pairs))],
                    "first_frame": [str(p) for p in frames[0]],
                    "fingerprint": inputs_key({"pairs": ",".join(f"{a}:{b}" for a, b in pairs),
                                               **{f"pair {i}": key for i, key in enumerate(keys)}})},
                   outdir / "settings.json")
    return series, pair


class _MergedFrames(Sequence):
    """Frame ``k`` of every pair side by side, read from the pairs' frame files when asked for
    (memory does not grow with the series)."""

    def __init__(self, parts: list[tuple[FrameStore, list[dict[str, str]]]]) -> None:
        self._parts = parts

    def __len__(self) -> int:
        return len(self._parts[0][1])

    def parts(self, k: int) -> list[StereoFrame]:
        out = []
        for store, inputs in self._parts:
            frame, _ = store.load(k, inputs[k])
            if frame is None:  # written by this run a moment ago: only another writer changes it
                raise InputError(f"{store.folder.parent}: frame {k}'s file changed while the pairs were merged")
            out.append(frame)
        return out

    def __getitem__(self, k: int) -> StereoFrame:
        if not 0 <= k < len(self):
            raise IndexError(k)
        parts = self.parts(k)

        def merged(name: str, axis: int):
            arrays = [getattr(f, name) for f in parts]
            return None if any(a is None for a in arrays) else np.concatenate(arrays, axis=axis)

        return StereoFrame(*(merged(name, axis) for name, axis in (
            ("points", 0), ("valid", 0), ("zncc", 0), ("ray_gap", 0), ("reproj_px", 0), ("pixels", 1),
            ("covariance", 0), ("displacement_covariance", 0), ("pixel_sigma", 1), ("subset", 0), ("track_mode", 1))))
