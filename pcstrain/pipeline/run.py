"""A series of frames to a point-cloud series, with per-frame files that make reruns resume.

Each finished frame is written atomically to ``OUTDIR/frames/frame_NNNNN.npz`` with the
digests of every input that shaped it (:mod:`pcstrain.pipeline.resume`); a rerun skips the
frames already there whose inputs all match and redoes the rest, saying what changed,
so an interrupted test costs nothing and a changed input never mixes with old frames.
One run at a time writes to a folder (a lock file names the other run). With subset DIC
every frame starts from frame 0's matches only, so frames are independent: processed in order or in parallel by dask
workers, the results are the same. Target dots (``ptv``, ``hybrid``) are tracked
frame to frame, in order.
"""
from __future__ import annotations

import dataclasses
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Callable

import numpy as np

from pcstrain.camera.rig import Rig
from pcstrain.pipeline.cluster import check_address, cluster, host_threads
from pcstrain.dic.engine import DICSettings
from pcstrain.errors import InputError
from pcstrain._atomic import make_folder
from pcstrain._heap import release_freed
from pcstrain.io.jsonio import write_json
from pcstrain.io.images import read_grey
from pcstrain.optics.cell import RAY_OK, camera_fluid_rays
from pcstrain.points import PointSeries
from pcstrain.dic.tracking import iter_track
from pcstrain.pipeline.frames import FramePieces, FrameStore, RunSettings, frame_inputs
from pcstrain.pipeline.outputs import frame_pieces, write_outputs
from pcstrain.pipeline.resume import OutdirLock, inputs_key
from pcstrain.stereo.reconstruct import MAX_REPROJ_PX, StereoFrame, StereoReconstructor
from pcstrain.stereo.triangulate import triangulate_pixels
from pcstrain.stereo.targets import reconstruct_targets

log = logging.getLogger(__name__)


def _report_redone(outdir: Path, redone: dict[int, list[str]]) -> None:
    """One warning naming the saved frames that are redone and the inputs that changed since."""
    if not redone:
        return
    what = sorted({name for names in redone.values() for name in names})
    ks = sorted(redone)
    log.warning("%s: redoing saved frame%s %s: %s changed since %s saved", outdir, "s" if len(ks) > 1 else "",
                ", ".join(map(str, ks[:10])) + (" ..." if len(ks) > 10 else ""), ", ".join(what),
                "they were" if len(ks) > 1 else "it was")


#: A frame whose median reprojection residual exceeds frame 0's by this factor and by
#: RESIDUAL_FLOOR_PX is warned about: its cameras' images disagree about where the points are.
RESIDUAL_JUMP = 3.0
RESIDUAL_FLOOR_PX = 0.1

def _read_checked(path: Path, shape: tuple[int, int], native: bool = False) -> np.ndarray:
    img = read_grey(path, native=native)
    if img.shape != shape:
        raise InputError(f"{path}: image is {img.shape[1]}x{img.shape[0]}, frame 0 of this camera is "
                         f"{shape[1]}x{shape[0]}")
    return img


def _frame_task(recon: StereoReconstructor, paths: list[Path], shapes: list[tuple[int, int]], k: int,
                totals: dict[str, int]) -> tuple[int, StereoFrame, FramePieces]:
    """One frame and its output pieces on a dask worker; the client saves what it returns (workers need
    no access to OUTDIR)."""
    from distributed import get_worker

    from pcstrain.pipeline.cluster import use_core_share

    use_core_share(totals)
    for p in paths:
        if not Path(p).is_file():
            raise InputError(f"dask worker {get_worker().address} cannot read {p}: the workers need the images at the "
                             f"same path as this machine (a shared filesystem)")
    frame, _ = recon.frame([_read_checked(p, shape, native=True) for p, shape in zip(paths, shapes)])
    return k, frame, frame_pieces(k, frame, recon.frame0)


def reconstruct_series(rig: Rig, frames: list[list[Path]], outdir: Path, settings: DICSettings = DICSettings(),
                       roi: np.ndarray | None = None, workers: int = 1, scheduler: str | None = None,
                       progress: Callable[[int, int], None] | None = None, mode: str = "dic",
                       reference: str = "first") -> PointSeries:
    """Reconstruct every frame and write the outputs (points.csv, series.h5, VTP/PVD, PLY, settings.json).

    Parameters
    ----------
    rig, frames, outdir, settings, roi, workers, scheduler, progress
        As in :class:`RunSettings`.
    mode : str
        ``dic`` (subset DIC on a grid), ``ptv`` (target dots by blob centroid) or ``hybrid``
        (target dots by blob-guided DIC), the last two matched between cameras by label.
    reference : str
        With ``dic`` and ``hybrid``, ``first`` matches every frame against frame 0; ``previous``
        tracks each camera's view of the points frame to frame (incremental correlation, for
        deformations too large for one match: each frame against the previous frame's images
        at its positions, the displacements accumulated) and triangulates the tracked pixels.
        The ids and frame-0 positions are those of ``first``, so strain stays relative to
        frame 0; each step's matching error adds to the next (a random walk over the frames).

    Returns
    -------
    PointSeries
        Positions in mm, in the calibration's world frame.

    Raises
    ------
    InputError
        On bad settings (see :class:`RunSettings`), unreadable images, another run writing
        to ``outdir``, or a frame 0 with no reconstructed point.
    """
    return run(RunSettings(rig, frames, outdir, settings, roi, workers, scheduler, progress, mode, reference))


def run(job: RunSettings) -> PointSeries:
    """Carry out one reconstruction run (see :func:`reconstruct_series`).

    Parameters
    ----------
    job : RunSettings

    Returns
    -------
    PointSeries
    """
    make_folder(job.outdir)
    with OutdirLock(job.outdir):
        job.store.folder.mkdir(exist_ok=True)
        return _reconstruct_locked(job)


class _Images:
    """Frame 0's images in memory, every other frame's read (and checked against them) when asked for;
    ``native``: in the file's own type (subset DIC takes any), a fraction of float64's memory."""

    def __init__(self, frames: list[list[Path]], native: bool = False) -> None:
        self.frames, self.native = frames, native
        self.first = [read_grey(p, native=native) for p in frames[0]]

    def __call__(self, k: int, c: int) -> np.ndarray:
        return self.first[c] if k == 0 else _read_checked(self.frames[k][c], self.first[c].shape, self.native)

    def camera(self, c: int, start: int = 0):
        """Camera ``c``'s images from frame ``start`` on."""
        for k in range(start, len(self.frames)):
            yield self(k, c)


def _reconstruct_locked(job: RunSettings) -> PointSeries:
    rig, frames = job.rig, job.frames
    _check_cell(rig)
    images = _Images(frames, native=job.mode == "dic")
    inputs = frame_inputs(job)
    if job.mode in ("ptv", "hybrid"):
        # Dots are tracked frame to frame with their velocities; deterministic, so a rerun
        # simply repeats the (quick) tracking.
        ordered = reconstruct_targets(rig, [images.camera(c) for c in range(len(rig.cameras))], images.first,
                                      refine=job.mode == "hybrid", roi=job.roi, reference=job.reference)
        for k, frame in enumerate(ordered):
            job.store.save(k, frame, inputs[k])
    elif job.reference == "previous":
        ordered = _incremental_frames(job, images, inputs)
    else:
        ordered = _dic_frames(job, images, inputs)
    _check_frames(rig, ordered, frames)
    release_freed()  # the frames' working arrays are gone: the writers start from a small heap
    series = _series_of(ordered)
    # Each frame's pieces as saved with it by a dask worker; made here for the frames of this process (made
    # with them, the VTK libraries would sit beside every frame's DIC working memory) and older frame files.
    write_outputs(series, ordered, rig, job.outdir,
                  pieces=lambda k: job.store.pieces(k, inputs[k]) or frame_pieces(k, ordered[k], ordered[0]))
    job.store.remove_beyond(len(frames))
    write_json({"mode": job.mode, "reference": job.reference, "dic": dataclasses.asdict(job.settings),  # for the report
                "cameras": rig.names, "cell": rig.cell is not None, "frames": len(frames),
                "roi_bounds_px": None if job.roi is None else _bounds(job.roi),
                "first_frame": [str(p) for p in frames[0]], "fingerprint": inputs_key(inputs[0])},
               job.outdir / "settings.json")
    return series


def _bounds(mask: np.ndarray) -> list[int]:
    ys, xs = np.nonzero(mask)
    return [int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())] if len(xs) else []


def _check_cell(rig: Rig) -> None:
    """Warn when the cell block lets (almost) none of the reference camera's rays into the fluid."""
    if rig.cell is None:
        return
    cam = rig.reference
    w, h = cam.image_size
    uv = np.stack(np.meshgrid(np.linspace(0, w - 1, 24), np.linspace(0, h - 1, 20)), axis=-1).reshape(-1, 2)
    reach = np.mean(camera_fluid_rays(cam, rig.cell, uv).status == RAY_OK)
    if reach < 0.01:
        log.warning("the cell block lets %.1f %% of camera %s's rays into the cell (they miss the wall or are totally "
                    "reflected): check r_inner, r_outer, axis_point and axis_dir", 100 * reach, rig.names[0])


def _check_frames(rig: Rig, ordered: list[StereoFrame], frames: list[list[Path]]) -> None:
    """Refuse a series with no reference points; warn where the results say the setup is wrong."""
    f0 = ordered[0]
    if not f0.valid.any():
        hint = " or that the cell block is right" if rig.cell is not None else ""
        raise InputError(f"{frames[0][0]}: no point was matched in every camera and triangulated; check the ROI, "
                         f"that calibration.json belongs to these images{hint}")
    reproj = float(np.median(f0.reproj_px[f0.valid]))
    if reproj > MAX_REPROJ_PX:
        log.warning("the calibration does not fit these images: median reprojection residual %.1f px at frame 0 "
                    "(a fitting calibration gives well under %.0f px)", reproj, MAX_REPROJ_PX)
    jumps = []
    for k, f in enumerate(ordered[1:], start=1):
        if f.valid.any():
            med = float(np.median(f.reproj_px[f.valid]))
            if med > max(RESIDUAL_JUMP * reproj, reproj + RESIDUAL_FLOOR_PX):
                jumps.append((k, med))
    if jumps:
        k, med = jumps[0]
        log.warning("frame %d (%s): median reprojection residual %.2f px against %.2f px at frame 0 (%d frames so): "
                    "its images may not be a pair of one moment, or the rig moved", k,
                    ", ".join(p.name for p in frames[k]), med, reproj, len(jumps))
    n0 = int(f0.valid.sum())
    poor = [k for k, f in enumerate(ordered) if f.valid.sum() < 0.5 * n0]
    if poor:
        log.warning("frames %s: fewer than half of frame 0's %d points valid (first: %s)",
                    ", ".join(map(str, poor[:10])) + (" ..." if len(poor) > 10 else ""), n0, frames[poor[0]][0])


def _incremental_frames(job: RunSettings, images: _Images, inputs: list[dict[str, str]]) -> list[StereoFrame]:
    """Frame 0 by stereo DIC; then each camera's view of the points tracked frame to frame.

    Each frame is saved as it is done; a rerun resumes after the last unbroken finished
    frame, restarting every camera's track from the pixels saved there (a point is
    still tracked exactly where its pixels are finite), so it ends identical.
    """
    n, store = len(job.frames), job.store
    recon = StereoReconstructor(job.rig, images.first, job.settings, job.roi)
    out = [recon.frame0]
    store.save(0, recon.frame0, inputs[0])
    for k in range(1, n):
        done, why = store.load(k, inputs[k])
        if done is None:
            # Every later frame is tracked from this one: all of them are redone.
            _report_redone(job.outdir, {j: why for j in range(k, n)} if why else {})
            break
        out.append(done)
    K = len(out) - 1
    if K:
        log.warning("resuming: %d of %d frames already done", K, n - 1)
    if K == n - 1:
        return out
    last = out[K]
    cams = range(len(images.first))
    tracked = [last.valid if K == 0 else np.all(np.isfinite(last.pixels[c]), axis=1) for c in cams]
    tracks = [iter_track(images.camera(c, K), job.settings, reference="previous",
                         start=(last.pixels[c], tracked[c], recon.reference.grid)) for c in cams]
    for tr in tracks:
        next(tr)  # frame K itself
    for k in range(K + 1, n):
        views = [next(tr) for tr in tracks]
        pixels = np.stack([v.positions for v in views])
        valid = np.all([v.valid for v in views], axis=0)
        zn = np.fmin.reduce(np.stack([v.zncc for v in views]), axis=0)
        X, gap, reproj, ok = triangulate_pixels(job.rig, np.where(valid[None, :, None], pixels, np.nan))
        frame = StereoFrame.assemble(X, valid & ok, zn, gap, reproj, pixels)
        store.save(k, frame, inputs[k])
        out.append(frame)
        job.tick(k)
    return out


def _dic_frames(job: RunSettings, images: _Images, inputs: list[dict[str, str]]) -> Sequence[StereoFrame]:
    """Subset-DIC frames, each from frame 0's matches alone: skipped when already done, else run in any order."""
    n, store = len(job.frames), job.store
    if job.scheduler:
        check_address(job.scheduler)  # before frame 0's work, not after it
    recon = StereoReconstructor(job.rig, images.first, job.settings, job.roi)
    store.save(0, recon.frame0, inputs[0])
    todo, redone = [], {}
    for k in range(1, n):
        done, why = store.load(k, inputs[k])
        if done is None:
            todo.append(k)
            if why:
                redone[k] = why
    _report_redone(job.outdir, redone)
    if len(todo) < n - 1:
        log.warning("resuming: %d of %d frames already done", n - 1 - len(todo), n - 1)

    if job.workers > 1 or job.scheduler:
        if todo:
            with cluster(job.workers, job.scheduler) as client:
                _cluster_frames(client, job, recon, todo, [img.shape for img in images.first], inputs)
    else:
        for k in todo:
            frame, _ = recon.frame([images(k, c) for c in range(len(images.first))])
            store.save(k, frame, inputs[k])
            # Not kept: memory stays flat over a long series; the files are read back at the end.
            job.tick(k)
    return _SavedFrames(store, inputs, recon.frame0)


class _SavedFrames(Sequence):
    """The frames of a series as saved, each read back from its file when asked for, so that
    memory does not grow with the number of frames."""

    def __init__(self, store: FrameStore, inputs: list[dict[str, str]], first: StereoFrame) -> None:
        self.store, self.inputs, self.first = store, inputs, first

    def __len__(self) -> int:
        return len(self.inputs)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        k = range(len(self))[k]
        frame = self.first if k == 0 else self.store.load(k, self.inputs[k])[0]
        if frame is None:
            raise InputError(f"{self.store.folder}: frame {k}'s file vanished or changed during the run")
        return frame


def _series_of(frames: Sequence[StereoFrame]) -> PointSeries:
    """The point series of the frames, filled one frame at a time (never all frames' files at once)."""
    F, n = len(frames), len(frames[0].valid)
    positions, valid, quality = np.empty((F, n, 3)), np.empty((F, n), bool), np.empty((F, n))
    for k, f in enumerate(frames):
        positions[k], valid[k], quality[k] = f.points, f.valid, f.zncc
    return PointSeries.from_arrays(positions, ids=np.arange(n), valid=valid, quality=quality)


def _cluster_frames(client, job: RunSettings, recon: StereoReconstructor, todo: list[int],
                    shapes: list[tuple[int, int]], inputs: list[dict[str, str]]) -> None:
    """Frames ``todo`` on a dask cluster, each saved here as it arrives.

    The reconstructor goes to every worker once; a worker that dies mid-run has its
    frames redone elsewhere (also on a worker that joins later), and since frames are
    independent the files are the same whichever worker made them. Paths go out
    absolute, so workers started in another folder find the same files.
    """
    from distributed import KilledWorker, as_completed

    frames = job.frames
    shared = client.scatter(recon, broadcast=True, hash=False)
    totals = host_threads(client)
    futures = {client.submit(_frame_task, shared, [Path(p).absolute() for p in frames[k]], shapes, k, totals,
                             pure=False): k for k in todo}
    try:
        for fut in as_completed(list(futures)):
            try:
                k, frame, pieces = fut.result()
            except KilledWorker as exc:
                raise InputError(f"{frames[futures[fut]][0]}: this frame's task ended {exc.allowed_failures + 1} dask "
                                 "workers in turn (out of memory?)") from None
            fut.release()  # the worker may drop it: memory stays flat over a long series
            job.store.save(k, frame, inputs[k], pieces)
            job.tick(k)
    finally:
        client.cancel(list(futures) + [shared])
