"""A reconstruction's output files: each frame's own pieces (its points.csv rows, VTP and PLY, series.h5
chunks), made with the frame on its dask worker so that they are made in parallel, and the run's files
assembled from them (points.csv, series.h5, the VTP/PLY per frame with the PVD index)."""
from __future__ import annotations

import json
import zlib
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from pcstrain._atomic import atomic_open, atomic_path, atomic_write, make_folder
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
    """Frame ``k``'s rows of points.csv, its VTP and PLY clouds and its chunks of series.h5, as the run's
    files hold them.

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
    ok, displacement = frame.valid, both.positions[1] - both.positions[0]
    fields = {"id": both.ids[ok], "zncc": frame.zncc[ok], "reprojection_px": frame.reproj_px[ok],
              "displacement_mm": displacement[ok]}
    ply = ply_bytes(frame.points[ok], fields)
    if frame.covariance is not None:
        fields.update(_uncertainty_fields(frame, ok))
    if frame.subset is not None:
        fields["subset_px"] = frame.subset[ok]
    if frame.track_mode is not None:
        # Per point the highest code over its cameras: hybrid's 2 (DIC only) where any camera lost the blob.
        fields["track_mode"] = frame.track_mode[:, ok].max(axis=0)
    h5 = _h5_chunks(_h5_arrays(frame, first, displacement))
    return FramePieces(csv, vtp_bytes(surface_polydata(frame.points[ok], None, fields)), ply, h5)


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
    import h5py

    first = frames[0]
    if pieces is None:
        def pieces(k: int) -> FramePieces:
            return frame_pieces(k, frames[k], first, series.ids, pair)

    store = FrameStore(outdir)
    make_folder(store.folder)
    F = series.n_frames
    extra = {} if pair is None else {"pair": np.asarray(pair, dtype=np.int64)}
    # One temporary file each for points.csv and series.h5, filled here (a nested atomic write would leave
    # its temporary behind when an interrupt rolls the outputs back); the frames' pieces go in frame by frame.
    with atomic_open(outdir / "points.csv", "wb") as csv, atomic_path(outdir / "series.h5") as tmp:
        with h5py.File(tmp, "w") as h5:
            fill_series_h5(h5, series, cameras=np.array(rig.names if pairs is None else pairs, dtype="S"), **extra)
            layout = _h5_arrays(first, first, series.positions[0])
            datasets = {name: h5.create_dataset(name, (F,) + a.shape, a.dtype, chunks=(1,) + a.shape,
                                                shuffle=True, compression="gzip", compression_opts=GZIP_LEVEL)
                        for name, a in layout.items()}
            if "track_mode" in datasets:
                datasets["track_mode"].attrs["codes"] = json.dumps(MODE_TEXT)
            csv.write(points_csv_header(pair is not None))
            for k in range(F):
                piece = pieces(k)
                csv.write(piece.csv)
                atomic_write(store.path(k, ".vtp"), piece.vtp)
                atomic_write(store.path(k, ".ply"), piece.ply)
                for name, dset in datasets.items():
                    dset.id.write_direct_chunk((k,) + (0,) * len(layout[name].shape), piece.h5[name])
    write_pvd(outdir / "points.pvd", [f"{FrameStore.FOLDER}/{store.path(k, '.vtp').name}" for k in range(F)])


#: series.h5's per-frame arrays beyond the positions: the frame's attribute (None: the displacement) -> dataset.
#: Those a frame may lack (uncertainties with subset DIC only, adaptive subset sizes, target dots' tracking
#: modes) are in the file when frame 0 has them, NaN in a frame that has none.
FRAME_ARRAYS = {None: "displacements", "pixels": "pixels", "ray_gap": "ray_gap", "reproj_px": "reproj_px",
                "covariance": "covariance", "displacement_covariance": "displacement_covariance",
                "pixel_sigma": "pixel_sigma", "subset": "subset_px", "track_mode": "track_mode"}
#: series.h5's per-frame datasets: byte shuffle then gzip at this level (stock HDF5 filters, which h5py,
#: MATLAB and the HDF5 tools read). Each frame's chunks are deflated with zlib's run-length strategy, a
#: standard deflate stream that any gzip filter inflates: after the shuffle a float's low bytes are noise,
#: where searching for repeats is wasted. Measured per 11k-point frame: 31 ms CPU for 0.79 of the raw
#: size, against 60 ms for 0.77 with the default strategy (gzip level 4 alone 112 ms for 0.93).
GZIP_LEVEL = 1


def _h5_arrays(frame: StereoFrame, first: StereoFrame, displacement: np.ndarray) -> dict[str, np.ndarray]:
    """The frame's per-frame arrays of series.h5 by dataset name, in the datasets' types."""
    out = {}
    for attr, name in FRAME_ARRAYS.items():
        like = displacement if attr is None else getattr(first, attr)
        if like is None:
            continue  # frame 0 has none: neither has the file
        value = displacement if attr is None else getattr(frame, attr)
        out[name] = np.ascontiguousarray(np.full(like.shape, np.nan) if value is None else value,
                                         np.int8 if attr == "track_mode" else float)
    return out


def _h5_chunks(arrays: dict[str, np.ndarray]) -> dict[str, bytes]:
    """Each array as its chunk of series.h5 (a chunk holds one frame) through HDF5's shuffle filter (each
    byte of the elements in turn) and deflate (run-length strategy, see :data:`GZIP_LEVEL`)."""
    out = {}
    for name, a in arrays.items():
        deflate = zlib.compressobj(GZIP_LEVEL, zlib.DEFLATED, zlib.MAX_WBITS, 8, zlib.Z_RLE)
        out[name] = deflate.compress(a.view(np.uint8).reshape(-1, a.itemsize).T.tobytes()) + deflate.flush()
    return out
