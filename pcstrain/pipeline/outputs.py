"""A reconstruction's output files: each frame's own pieces (its points.csv rows, VTP and PLY), made
with the frame so that they are made in parallel, and the run's files assembled from them
(points.csv, series.h5, the VTP/PLY per frame with the PVD index)."""
from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from pcstrain._atomic import atomic_open, atomic_path, make_folder
from pcstrain.dic.ptv import MODE_TEXT
from pcstrain.io.clouds import ply_bytes
from pcstrain.io.points_files import fill_series_h5, points_csv_header, points_csv_rows
from pcstrain.io.vtk import vtp_bytes, write_pvd
from pcstrain.pipeline.frames import FramePieces, FrameStore
from pcstrain.points import PointSeries
from pcstrain.render.maps import surface_polydata

if TYPE_CHECKING:
    from pcstrain.camera.rig import Rig
    from pcstrain.stereo.reconstruct import StereoFrame


def frame_pieces(k: int, frame: StereoFrame, first: StereoFrame, ids: np.ndarray | None = None,
                 pair: np.ndarray | None = None) -> FramePieces:
    """Frame ``k``'s rows of points.csv and its VTP and PLY clouds, as the run's files hold them.

    Parameters
    ----------
    k : int
    frame, first : StereoFrame
        Frame ``k`` and frame 0 (whose positions the displacements are measured from).
    ids : (N,) int ndarray, optional
        The points' ids (default ``0 .. N-1``).
    pair : (N,) int ndarray, optional
        Each point's stereo pair (a merged 360-degree series): the ``pair`` column of points.csv.

    Returns
    -------
    FramePieces
    """
    # The two frames as a series holds them (invalid positions and quality NaN).
    both = PointSeries.from_arrays(np.stack([first.points, frame.points]), ids, np.stack([first.valid, frame.valid]),
                                   np.stack([first.zncc, frame.zncc]))
    csv = points_csv_rows(k, both.ids, both.positions[1], both.quality[1], both.valid[1], pair)
    # Only the valid points, each with its id; a displacement with no frame-0 position stays NaN.
    ok = frame.valid
    fields = {"id": both.ids[ok], "zncc": frame.zncc[ok], "reprojection_px": frame.reproj_px[ok],
              "displacement_mm": (both.positions[1] - both.positions[0])[ok]}
    ply = ply_bytes(frame.points[ok], fields)
    if frame.covariance is not None:
        fields.update(_uncertainty_fields(frame, ok))
    if frame.subset is not None:
        fields["subset_px"] = frame.subset[ok]
    if frame.track_mode is not None:
        # Per point the highest code over its cameras: hybrid's 2 (DIC only) where any camera lost the blob.
        fields["track_mode"] = frame.track_mode[:, ok].max(axis=0)
    return FramePieces(csv, vtp_bytes(surface_polydata(frame.points[ok], None, fields)), ply)


def _uncertainty_fields(frame: StereoFrame, ok: np.ndarray) -> dict[str, np.ndarray]:
    """Per-point arrays of a frame's VTP: position sigma and covariance, displacement sigma, pixel sigmas."""
    cov, dcov = frame.covariance[ok], frame.displacement_covariance[ok]
    return {"sigma_mm": np.sqrt(np.diagonal(cov, axis1=1, axis2=2)), "covariance_mm2": cov.reshape(-1, 9),
            "displacement_sigma_mm": np.sqrt(np.diagonal(dcov, axis1=1, axis2=2)),
            "pixel_sigma_px": np.transpose(frame.pixel_sigma[:, ok], (1, 0, 2)).reshape(int(ok.sum()),
                                                                                     2 * len(frame.pixel_sigma))}


def write_outputs(series: PointSeries, frames: Sequence[StereoFrame], rig: Rig, outdir: Path,
                  pairs: list[tuple[str, str]] | None = None, pair: np.ndarray | None = None,
                  pieces: Callable[[int], FramePieces] | None = None) -> None:
    """points.csv, series.h5 (with pixels per camera and ray gaps), per-frame VTP with a PVD index, and PLY.

    Parameters
    ----------
    series : PointSeries
    frames : sequence of StereoFrame
        The frames of ``series`` (read one at a time).
    rig : Rig
    outdir : Path
    pairs : list of (str, str), optional
        A merged 360-degree series: ``pair`` gives each point's pair index, points.csv gets
        the ``pair`` column, series.h5 the ``pair`` array, and ``pixels[k, c]`` is camera
        ``c`` of the point's own pair (``cameras`` then lists the pairs' names).
    pair : (N,) int ndarray, optional
    pieces : callable, optional
        Frame ``k``'s :class:`FramePieces` (e.g. as saved with the frame); made here from
        ``frames`` when not given.
    """
    if pieces is None:
        first = frames[0]

        def pieces(k: int) -> FramePieces:
            return frame_pieces(k, frames[k], first, series.ids, pair)

    _write_pieces(pieces, series.n_frames, outdir, pair is not None)
    _write_series_h5(series, frames, rig, outdir, pairs, pair)


def _write_pieces(pieces: Callable[[int], FramePieces], n_frames: int, outdir: Path, pair: bool) -> None:
    """points.csv from the frames' rows in frame order, and each frame's VTP and PLY, then the PVD index."""
    store = FrameStore(outdir)
    make_folder(store.folder)
    with atomic_open(outdir / "points.csv", "wb") as csv:
        csv.write(points_csv_header(pair))
        for k in range(n_frames):
            piece = pieces(k)
            csv.write(piece.csv)
            write_file(store.path(k, ".vtp"), piece.vtp)
            write_file(store.path(k, ".ply"), piece.ply)
    write_pvd(outdir / "points.pvd", FrameStore.FOLDER, n_frames)


def write_file(path: Path, data: bytes) -> None:
    """``data`` as the file ``path``, atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def _write_series_h5(series: PointSeries, frames: Sequence[StereoFrame], rig: Rig, outdir: Path,
                     pairs: list[tuple[str, str]] | None, pair: np.ndarray | None) -> None:
    import h5py

    extra = {} if pair is None else {"pair": np.asarray(pair, dtype=np.int64)}
    with atomic_path(outdir / "series.h5") as tmp:
        # One temporary file, filled here (a nested atomic write would leave its temporary behind
        # when an interrupt rolls the outputs back); the per-frame arrays go in frame by frame.
        F, n = series.valid.shape
        with h5py.File(tmp, "w") as h5:
            fill_series_h5(h5, series, cameras=np.array(rig.names if pairs is None else pairs, dtype="S"), **extra)
            def per_frame(name: str, shape: tuple[int, ...], dtype=float):
                return h5.create_dataset(name, (F,) + shape, dtype, chunks=(1,) + shape, compression="gzip")

            disp, pix = per_frame("displacements", (n, 3)), per_frame("pixels", frames[0].pixels.shape)
            gap, reproj = per_frame("ray_gap", (n,)), per_frame("reproj_px", (n,))
            # Uncertainties (subset DIC only) and adaptive subset sizes: NaN in a frame that has none.
            optional = {"covariance": (n, 3, 3), "displacement_covariance": (n, 3, 3),
                        "pixel_sigma": frames[0].pixels.shape, "subset": (n,), "track_mode": frames[0].pixels.shape[:2]}
            unc = {name: per_frame("subset_px" if name == "subset" else name, shape,
                                   np.int8 if name == "track_mode" else float)
                   for name, shape in optional.items() if getattr(frames[0], name) is not None}
            if "track_mode" in unc:
                unc["track_mode"].attrs["codes"] = json.dumps(MODE_TEXT)
            for k, f in enumerate(frames):
                disp[k] = series.positions[k] - series.positions[0]
                pix[k], gap[k], reproj[k] = f.pixels, f.ray_gap, f.reproj_px
                for name, dset in unc.items():
                    value = getattr(f, name)
                    dset[k] = np.nan if value is None else value
