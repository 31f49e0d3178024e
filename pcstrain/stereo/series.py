"""A series of frames to a point-cloud series, with per-frame files that make reruns resume.

Each finished frame is written atomically to ``OUTDIR/frames/frame_NNNNN.npz`` with the
digests of every input that shaped it (:mod:`pcstrain.stereo.resume`); a rerun skips the
frames already there whose inputs all match and redoes the rest, saying what changed,
so an interrupted test costs nothing and a changed input never mixes with old frames.
One run at a time writes to a folder (a lock file names the other run). With subset DIC
every frame starts from frame 0's matches only, so frames are independent: processed in order or in parallel by dask
workers, the results are the same. Target dots (``ptv``, ``hybrid``) are tracked
frame to frame, in order.
"""
from __future__ import annotations

import dataclasses
import json
import logging
from collections.abc import Sequence
from pathlib import Path
from typing import Callable

import numpy as np

from pcstrain.camera.rig import Rig
from pcstrain.cluster import check_address, cluster, host_threads
from pcstrain.dic.engine import DICSettings
from pcstrain.errors import InputError
from pcstrain.io.atomic import atomic_open, atomic_path, make_folder
from pcstrain.io.clouds import write_ply
from pcstrain.io.jsonio import write_json
from pcstrain.io.images import read_grey
from pcstrain.optics.cell import RAY_OK, camera_fluid_rays
from pcstrain.series import PointSeries, fill_series_h5, write_points_csv
from pcstrain.dic.series import iter_track
from pcstrain.stereo.resume import OutdirLock, changed, frame_inputs, inputs_key
from pcstrain.stereo.reconstruct import MAX_REPROJ_PX, StereoFrame, StereoReconstructor, triangulate_pixels
from pcstrain.stereo.targets import reconstruct_targets

log = logging.getLogger(__name__)


#: A frame's optional arrays (subset DIC's uncertainties, adaptive subset sizes), saved and loaded when present.
UNCERTAINTY = ("covariance", "displacement_covariance", "pixel_sigma", "subset")


def _save_frame(path: Path, frame: StereoFrame, inputs: dict[str, str]) -> None:
    extra = {name: getattr(frame, name) for name in UNCERTAINTY if getattr(frame, name) is not None}
    with atomic_path(path, keep=True) as tmp:  # kept when the run is interrupted: a rerun resumes
        with open(tmp, "wb") as fh:
            np.savez(fh, points=frame.points, valid=frame.valid, zncc=frame.zncc, ray_gap=frame.ray_gap,
                     reproj_px=frame.reproj_px, pixels=frame.pixels, key=np.array(inputs_key(inputs)),
                     inputs=np.array(json.dumps(inputs)), **extra)


def _load_frame(path: Path, inputs: dict[str, str]) -> tuple[StereoFrame | None, list[str]]:
    """The saved frame if every input it was made from matches ``inputs``; else None and what differs."""
    if not path.is_file():
        return None, []
    try:
        with np.load(path) as z:
            if str(z["key"]) != inputs_key(inputs):
                return None, changed(json.loads(str(z["inputs"])) if "inputs" in z.files else None, inputs)
            return StereoFrame(z["points"], z["valid"], z["zncc"], z["ray_gap"], z["reproj_px"], z["pixels"],
                               *(z[name] if name in z.files else None for name in UNCERTAINTY)), []
    except (OSError, ValueError, KeyError):
        return None, ["a damaged frame file"]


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

def _read_checked(path: Path, shape: tuple[int, int]) -> np.ndarray:
    img = read_grey(path)
    if img.shape != shape:
        raise InputError(f"{path}: image is {img.shape[1]}x{img.shape[0]}, frame 0 of this camera is "
                         f"{shape[1]}x{shape[0]}")
    return img


def _frame_task(recon: StereoReconstructor, paths: list[Path], shapes: list[tuple[int, int]], k: int,
                totals: dict[str, int]) -> tuple[int, StereoFrame]:
    """One frame on a dask worker; the client saves what it returns (workers need no access to OUTDIR)."""
    from distributed import get_worker

    from pcstrain.cluster import use_core_share

    use_core_share(totals)
    for p in paths:
        if not Path(p).is_file():
            raise InputError(f"dask worker {get_worker().address} cannot read {p}: the workers need the images at the "
                             f"same path as this machine (a shared filesystem)")
    frame, _ = recon.frame([_read_checked(p, shape) for p, shape in zip(paths, shapes)])
    return k, frame


def reconstruct_series(rig: Rig, frames: list[list[Path]], outdir: Path, settings: DICSettings = DICSettings(),
                       roi: np.ndarray | None = None, workers: int = 1, scheduler: str | None = None,
                       progress: Callable[[int, int], None] | None = None, mode: str = "dic",
                       reference: str = "first") -> PointSeries:
    """Reconstruct every frame (``frames[k]`` = one image path per camera) and write the outputs.

    ``mode``: ``dic`` (subset DIC on a grid), ``ptv`` (target dots by blob centroid) or
    ``hybrid`` (target dots by blob-guided DIC), the last two matched between cameras by label.
    ``reference``: with ``dic``, ``first`` matches every frame against frame 0; ``previous``
    tracks each camera's view of the points frame to frame (incremental correlation, for
    deformations too large for one match) and triangulates the tracked pixels.
    """
    if reference not in ("first", "previous"):
        raise InputError(f"--reference {reference}: choose first or previous")
    if reference == "previous" and mode != "dic":
        raise InputError("--reference previous applies to --mode dic (target dots are tracked frame to frame anyway)")
    outdir = Path(outdir)
    make_folder(outdir)
    with OutdirLock(outdir):
        (outdir / "frames").mkdir(exist_ok=True)
        return _reconstruct_locked(rig, frames, outdir, settings, roi, workers, scheduler, progress, mode, reference)


def _reconstruct_locked(rig: Rig, frames: list[list[Path]], outdir: Path, settings: DICSettings,
                        roi: np.ndarray | None, workers: int, scheduler: str | None,
                        progress: Callable[[int, int], None] | None, mode: str, reference: str) -> PointSeries:
    _check_cell(rig)
    images0 = [read_grey(p) for p in frames[0]]
    inputs = frame_inputs(rig, frames, settings, roi, mode, reference)

    def read(k: int, c: int) -> np.ndarray:
        return _read_checked(frames[k][c], images0[c].shape)

    def camera_frames(c: int):
        yield images0[c]
        for k in range(1, len(frames)):
            yield read(k, c)

    if mode in ("ptv", "hybrid"):
        # Dots are tracked frame to frame with their velocities; deterministic, so a rerun
        # simply repeats the (quick) tracking.
        ordered = reconstruct_targets(rig, [camera_frames(c) for c in range(len(rig.cameras))], images0,
                                      refine=mode == "hybrid", roi=roi)
        for k, frame in enumerate(ordered):
            _save_frame(outdir / "frames" / f"frame_{k:05d}.npz", frame, inputs[k])
    elif reference == "previous":
        ordered = _incremental_frames(rig, frames, images0, read, outdir, inputs, settings, roi, progress)
    elif mode == "dic":
        ordered = _dic_frames(rig, frames, images0, read, outdir, inputs, settings, roi, workers, scheduler, progress)
    else:
        raise InputError(f"--mode {mode}: choose dic, ptv or hybrid")
    _check_frames(rig, ordered, frames)
    series = _series_of(ordered)
    write_outputs(series, ordered, rig, outdir)
    _remove_stale_frames(outdir, len(frames))
    write_json({"mode": mode, "reference": reference, "dic": dataclasses.asdict(settings),  # for the report
                "cameras": rig.names, "cell": rig.cell is not None, "frames": len(frames),
                "roi_bounds_px": None if roi is None else _bounds(roi),
                "first_frame": [str(p) for p in frames[0]], "fingerprint": inputs_key(inputs[0])},
               outdir / "settings.json")
    return series


def _remove_stale_frames(outdir: Path, n_frames: int) -> None:
    """Frame files beyond this series (left by a longer earlier run) go, so the folder holds one run."""
    for path in (outdir / "frames").glob("frame_*.*"):
        stem = path.name.split(".")[0][len("frame_"):]
        if stem.isdigit() and int(stem) >= n_frames and path.suffix in (".npz", ".vtp", ".ply"):
            path.unlink(missing_ok=True)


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


def _incremental_frames(rig: Rig, frames: list[list[Path]], images0: list[np.ndarray],
                        read: Callable[[int, int], np.ndarray], outdir: Path, inputs: list[dict[str, str]],
                        settings: DICSettings, roi: np.ndarray | None,
                        progress: Callable[[int, int], None] | None) -> list[StereoFrame]:
    """Frame 0 by stereo DIC; then each camera's view of the points tracked frame to frame.

    Each frame is saved as it is done; a rerun resumes after the last unbroken finished
    frame, restarting every camera's track from the pixels saved there (a point is
    still tracked exactly where its pixels are finite), so it ends identical.
    """
    recon = StereoReconstructor(rig, images0, settings, roi)
    out = [recon.frame0]
    _save_frame(outdir / "frames" / "frame_00000.npz", recon.frame0, inputs[0])
    for k in range(1, len(frames)):
        done, why = _load_frame(outdir / "frames" / f"frame_{k:05d}.npz", inputs[k])
        if done is None:
            # Every later frame is tracked from this one: all of them are redone.
            _report_redone(outdir, {j: why for j in range(k, len(frames))} if why else {})
            break
        out.append(done)
    K = len(out) - 1
    if K:
        log.warning("resuming: %d of %d frames already done", K, len(frames) - 1)
    if K == len(frames) - 1:
        return out
    last = out[K]
    tracked = [last.valid if K == 0 else np.all(np.isfinite(last.pixels[c]), axis=1) for c in range(len(images0))]

    def camera_frames(c: int):
        yield images0[c] if K == 0 else read(K, c)
        for k in range(K + 1, len(frames)):
            yield read(k, c)

    tracks = [iter_track(camera_frames(c), settings, reference="previous",
                         start=(last.pixels[c], tracked[c], recon.reference.grid)) for c in range(len(images0))]
    for tr in tracks:
        next(tr)  # frame K itself
    for k in range(K + 1, len(frames)):
        views = [next(tr) for tr in tracks]
        pixels = np.stack([v.positions for v in views])
        valid = np.all([v.valid for v in views], axis=0)
        zn = np.fmin.reduce(np.stack([v.zncc for v in views]), axis=0)
        X, gap, reproj, ok = triangulate_pixels(rig, np.where(valid[None, :, None], pixels, np.nan))
        frame = StereoFrame.assemble(X, valid & ok, zn, gap, reproj, pixels)
        _save_frame(outdir / "frames" / f"frame_{k:05d}.npz", frame, inputs[k])
        out.append(frame)
        if progress:
            progress(k, len(frames) - 1)
    return out


def _dic_frames(rig: Rig, frames: list[list[Path]], images0: list[np.ndarray], read: Callable[[int, int], np.ndarray],
                outdir: Path, inputs: list[dict[str, str]], settings: DICSettings, roi: np.ndarray | None, workers: int,
                scheduler: str | None, progress: Callable[[int, int], None] | None) -> list[StereoFrame]:
    """Subset-DIC frames, each from frame 0's matches alone: skipped when already done, else run in any order."""
    if scheduler:
        check_address(scheduler)  # before frame 0's work, not after it
    recon = StereoReconstructor(rig, images0, settings, roi)
    _save_frame(outdir / "frames" / "frame_00000.npz", recon.frame0, inputs[0])
    todo, redone = [], {}
    for k in range(1, len(frames)):
        done, why = _load_frame(outdir / "frames" / f"frame_{k:05d}.npz", inputs[k])
        if done is None:
            todo.append(k)
            if why:
                redone[k] = why
    _report_redone(outdir, redone)
    if len(todo) < len(frames) - 1:
        log.warning("resuming: %d of %d frames already done", len(frames) - 1 - len(todo), len(frames) - 1)

    if workers > 1 or scheduler:
        if todo:
            with cluster(workers, scheduler) as client:
                _cluster_frames(client, recon, frames, todo, [img.shape for img in images0], outdir, inputs, progress)
    else:
        for k in todo:
            frame, _ = recon.frame([read(k, c) for c in range(len(images0))])
            _save_frame(outdir / "frames" / f"frame_{k:05d}.npz", frame, inputs[k])
            # Not kept: memory stays flat over a long series; the files are read back at the end.
            if progress:
                progress(k, len(frames) - 1)
    return _SavedFrames(outdir, inputs, recon.frame0, len(frames))


class _SavedFrames(Sequence):
    """The frames of a series as saved, each read back from its file when asked for, so that
    memory does not grow with the number of frames."""

    def __init__(self, outdir: Path, inputs: list[dict[str, str]], first: StereoFrame, n: int) -> None:
        self.outdir, self.inputs, self.first, self.n = outdir, inputs, first, n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(self.n))]
        k = range(self.n)[k]
        frame = self.first if k == 0 else _load_frame(self.outdir / "frames" / f"frame_{k:05d}.npz", self.inputs[k])[0]
        if frame is None:
            raise InputError(f"{self.outdir / 'frames'}: frame {k}'s file vanished or changed during the run")
        return frame


def _series_of(frames: Sequence[StereoFrame]) -> PointSeries:
    """The point series of the frames, filled one frame at a time (never all frames' files at once)."""
    F, n = len(frames), len(frames[0].valid)
    positions, valid, quality = np.empty((F, n, 3)), np.empty((F, n), bool), np.empty((F, n))
    for k, f in enumerate(frames):
        positions[k], valid[k], quality[k] = f.points, f.valid, f.zncc
    return PointSeries.from_arrays(positions, ids=np.arange(n), valid=valid, quality=quality)


def _cluster_frames(client, recon: StereoReconstructor, frames: list[list[Path]], todo: list[int],
                    shapes: list[tuple[int, int]], outdir: Path, inputs: list[dict[str, str]],
                    progress: Callable[[int, int], None] | None) -> None:
    """Frames ``todo`` on a dask cluster, each saved here as it arrives.

    The reconstructor goes to every worker once; a worker that dies mid-run has its
    frames redone elsewhere (also on a worker that joins later), and since frames are
    independent the files are the same whichever worker made them. Paths go out
    absolute, so workers started in another folder find the same files.
    """
    from distributed import KilledWorker, as_completed

    shared = client.scatter(recon, broadcast=True, hash=False)
    totals = host_threads(client)
    futures = {client.submit(_frame_task, shared, [Path(p).absolute() for p in frames[k]], shapes, k, totals,
                             pure=False): k for k in todo}
    try:
        for fut in as_completed(list(futures)):
            try:
                k, frame = fut.result()
            except KilledWorker as exc:
                raise InputError(f"{frames[futures[fut]][0]}: this frame's task ended {exc.allowed_failures + 1} dask "
                                 "workers in turn (out of memory?)") from None
            fut.release()  # the worker may drop it: memory stays flat over a long series
            _save_frame(outdir / "frames" / f"frame_{k:05d}.npz", frame, inputs[k])
            if progress:
                progress(k, len(frames) - 1)
    finally:
        client.cancel(list(futures) + [shared])


def _uncertainty_fields(frame: StereoFrame, ok: np.ndarray) -> dict[str, np.ndarray]:
    """Per-point arrays of a frame's VTP: position sigma and covariance, displacement sigma, pixel sigmas."""
    cov, dcov = frame.covariance[ok], frame.displacement_covariance[ok]
    return {"sigma_mm": np.sqrt(np.diagonal(cov, axis1=1, axis2=2)), "covariance_mm2": cov.reshape(-1, 9),
            "displacement_sigma_mm": np.sqrt(np.diagonal(dcov, axis1=1, axis2=2)),
            "pixel_sigma_px": np.transpose(frame.pixel_sigma[:, ok], (1, 0, 2)).reshape(int(ok.sum()), -1)}


def write_outputs(series: PointSeries, frames: Sequence[StereoFrame], rig: Rig, outdir: Path,
                  pairs: list[tuple[str, str]] | None = None, pair: np.ndarray | None = None) -> None:
    """points.csv, series.h5 (with pixels per camera and ray gaps), per-frame VTP with a PVD index, and PLY.

    With ``pairs`` (a merged 360-degree series), ``pair`` gives each point's pair index:
    points.csv gets the ``pair`` column, series.h5 the ``pair`` array, and ``pixels[k, c]``
    is camera ``c`` of the point's own pair (``cameras`` then lists the pairs' names).
    """
    import pyvista as pv

    import h5py

    write_points_csv(series, outdir / "points.csv", pair=pair)
    extra = {} if pair is None else {"pair": np.asarray(pair, dtype=np.int64)}
    with atomic_path(outdir / "series.h5") as tmp:
        # One temporary file, filled here (a nested atomic write would leave its temporary behind
        # when an interrupt rolls the outputs back); the per-frame arrays go in frame by frame.
        F, n = series.valid.shape
        with h5py.File(tmp, "w") as h5:
            fill_series_h5(h5, series, cameras=np.array(rig.names if pairs is None else pairs, dtype="S"), **extra)
            def per_frame(name: str, shape: tuple[int, ...]):
                return h5.create_dataset(name, (F,) + shape, float, chunks=(1,) + shape, compression="gzip")

            disp, pix = per_frame("displacements", (n, 3)), per_frame("pixels", frames[0].pixels.shape)
            gap, reproj = per_frame("ray_gap", (n,)), per_frame("reproj_px", (n,))
            # Uncertainties (subset DIC only) and adaptive subset sizes: NaN in a frame that has none.
            optional = {"covariance": (n, 3, 3), "displacement_covariance": (n, 3, 3),
                        "pixel_sigma": frames[0].pixels.shape, "subset": (n,)}
            unc = {name: per_frame("subset_px" if name == "subset" else name, shape)
                   for name, shape in optional.items() if getattr(frames[0], name) is not None}
            for k, f in enumerate(frames):
                disp[k] = series.positions[k] - series.positions[0]
                pix[k], gap[k], reproj[k] = f.pixels, f.ray_gap, f.reproj_px
                for name, dset in unc.items():
                    value = getattr(f, name)
                    dset[k] = np.nan if value is None else value
    entries = []
    for k, f in enumerate(frames):
        displacement = series.positions[k] - series.positions[0]
        ok = f.valid
        # Only the valid points, each with its id; a displacement with no frame-0 position stays NaN.
        fields = {"id": series.ids[ok], "zncc": f.zncc[ok], "reprojection_px": f.reproj_px[ok],
                  "displacement_mm": displacement[ok]}
        cloud = pv.PolyData(np.ascontiguousarray(f.points[ok]))
        if ok.any():  # a frame that lost every point is an empty cloud
            cloud.point_data.update(fields)
            if f.covariance is not None:
                cloud.point_data.update(_uncertainty_fields(f, ok))
            if f.subset is not None:
                cloud.point_data["subset_px"] = f.subset[ok]
        with atomic_path(outdir / "frames" / f"frame_{k:05d}.vtp") as tmp:
            cloud.save(str(tmp))
        write_ply(f.points[ok], fields, outdir / "frames" / f"frame_{k:05d}.ply")
        entries.append(f'    <DataSet timestep="{k}" file="frames/frame_{k:05d}.vtp"/>')
    with atomic_open(outdir / "points.pvd") as fh:
        fh.write('<?xml version="1.0"?>\n<VTKFile type="Collection" version="0.1">\n  <Collection>\n'
                 + "\n".join(entries) + "\n  </Collection>\n</VTKFile>\n")
