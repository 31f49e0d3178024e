"""A reconstruction run: its settings (:class:`RunSettings`, checked once), the digests of each
frame's inputs, and its saved frames (:class:`FrameStore`), which make a rerun resume."""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from pcstrain._atomic import atomic_path
from pcstrain.choices import Mode, Reference
from pcstrain.errors import InputError
from pcstrain.pipeline.resume import changed, digest, file_digest, inputs_key

if TYPE_CHECKING:
    from pcstrain.camera.rig import Rig
    from pcstrain.dic.engine import DICSettings
    from pcstrain.stereo.reconstruct import StereoFrame

#: Matching modes: subset DIC, target dots by blob centroid, target dots by blob-guided DIC.
MODES = Mode.values()
#: What each frame is matched against: frame 0, or the previous frame (tracked).
REFERENCES = Reference.values()


@dataclass
class RunSettings:
    """One reconstruction run: its inputs, where it writes and how it runs; checked once, on creation.

    Parameters
    ----------
    rig : Rig
    frames : list of list of Path
        ``frames[k][c]``: camera ``c``'s image of frame ``k``.
    outdir : Path
        The output folder (its frame files make a rerun resume).
    settings : DICSettings, optional
        The defaults when None.
    roi : (H, W) bool ndarray or None
        In the reference camera's image.
    workers : int
        Parallel frames (dask processes); 1 runs in this process.
    scheduler : str or None
        Address of a dask distributed scheduler.
    progress : callable (done, total) or None
    mode : str
        One of :data:`MODES`.
    reference : str
        One of :data:`REFERENCES`; ``previous`` applies to modes ``dic`` and ``hybrid``.

    Raises
    ------
    InputError
        On an unknown ``mode`` or ``reference``, ``reference`` previous with plain PTV, or ``workers`` < 1.
    """

    rig: Rig
    frames: list[list[Path]]
    outdir: Path
    settings: DICSettings | None = None
    roi: np.ndarray | None = None
    workers: int = 1
    scheduler: str | None = None
    progress: Callable[[int, int], None] | None = None
    mode: str = "dic"
    reference: str = "first"

    def __post_init__(self) -> None:
        if self.settings is None:
            from pcstrain.dic.engine import DICSettings  # OpenCV loads only when a run needs it

            self.settings = DICSettings()
        if self.mode not in MODES:
            raise InputError(f"`mode` {self.mode}: choose dic, ptv or hybrid")
        if self.reference not in REFERENCES:
            raise InputError(f"`reference` {self.reference}: choose first or previous")
        if self.reference == "previous" and self.mode == "ptv":
            raise InputError("`reference` previous applies to `mode` dic and hybrid (plain PTV has no reference image)")
        if self.workers < 1:
            raise InputError(f"`workers` {self.workers}: must be at least 1")
        self.outdir = Path(self.outdir)
        self.store = FrameStore(self.outdir)

    def tick(self, k: int) -> None:
        """Frame ``k`` is done."""
        if self.progress:
            self.progress(k, len(self.frames) - 1)


def frame_inputs(job: RunSettings) -> list[dict[str, str]]:
    """Digests of every input of each frame of a run (a dict of named digests per frame).

    Parameters
    ----------
    job : RunSettings
        Its rig, frames, DIC settings, region of interest, mode and reference shape each frame.

    Returns
    -------
    list of dict
        One per frame; equal dicts mean the frame would come out the same.
    """
    from pcstrain import __version__
    from pcstrain.io.calibration import rig_to_dict
    from pcstrain.stereo.reconstruct import TRACK_PREFILTER

    cal, roi, previous = rig_to_dict(job.rig), job.roi, job.reference == "previous"
    shared = {
        "pcstrain": __version__,
        "calibration": digest({k: cal.get(k) for k in ("cameras", "cell")}),
        # The tracking prefilter is the reconstruction's, not a setting, but it changes every frame.
        "settings": digest({"dic": dataclasses.asdict(job.settings), "mode": job.mode, "reference": job.reference,
                            "tracking prefilter": TRACK_PREFILTER}),
        "roi": "none" if roi is None else digest([list(roi.shape), hashlib.sha256(np.packbits(roi)).hexdigest()]),
    }
    images = [digest([file_digest(p) for p in cams]) for cams in job.frames]
    out = []
    chain = images[0]
    for k, own in enumerate(images):
        chain = digest([chain, own]) if previous and k else chain
        out.append({**shared, "reference images": images[0], "images": chain if previous else own})
    return out


@dataclass(frozen=True)
class FramePieces:
    """A frame's own shares of the run's outputs, made with the frame (on whichever worker made it).

    Parameters
    ----------
    csv : bytes
        Its rows of points.csv.
    vtp, ply : bytes
        Its point cloud's .vtp and .ply files.
    h5 : dict of bytes
        Its compressed chunk of each per-frame dataset of series.h5, by dataset name.
    """

    csv: bytes
    vtp: bytes
    ply: bytes
    h5: dict[str, bytes]

    #: Bumped whenever what goes into the pieces changes, so that pieces saved before are made again.
    FORMAT = 3


#: A frame's optional arrays (subset DIC's uncertainties, adaptive subset sizes, target dots' tracking modes),
#: saved and loaded when present.
OPTIONAL = ("covariance", "displacement_covariance", "pixel_sigma", "subset", "track_mode")
#: The fields of :class:`FramePieces`, in order.
PIECES = ("csv", "vtp", "ply")
_H5 = "piece_h5_"  # before the name of each of a frame's series.h5 chunks


class FrameStore:
    """The per-frame result files of one output folder: ``OUTDIR/frames/frame_NNNNN.npz``.

    Each file holds a :class:`~pcstrain.stereo.reconstruct.StereoFrame` and the digests of
    the inputs it was made from (:func:`frame_inputs`); :meth:`load` returns it only when
    they all match, so a rerun resumes without mixing old and new inputs.

    Parameters
    ----------
    outdir : path-like
        The run's output folder.
    """

    FOLDER = "frames"

    def __init__(self, outdir: str | os.PathLike) -> None:
        self.folder = Path(outdir) / self.FOLDER

    def path(self, k: int, suffix: str = ".npz") -> Path:
        """The file of frame ``k`` (``suffix`` ``.vtp`` or ``.ply``: the frame's cloud for other tools)."""
        return self.folder / f"frame_{k:05d}{suffix}"

    def saved(self) -> list[Path]:
        """The frame files there now, in order."""
        return sorted(self.folder.glob("frame_*.npz")) if self.folder.is_dir() else []

    def save(self, k: int, frame: StereoFrame, inputs: dict[str, str], pieces: FramePieces | None = None) -> None:
        """Write frame ``k`` and its output pieces atomically, in one file; it stays when the run is
        interrupted (a rerun resumes), and the pieces are never those of other inputs.

        Parameters
        ----------
        k : int
        frame : StereoFrame
        inputs : dict
            The frame's input digests (one of :func:`frame_inputs`).
        pieces : FramePieces, optional
            Made from ``frame`` (and frame 0 of the same inputs); without them they are made when
            the outputs are written.
        """
        extra = {name: getattr(frame, name) for name in OPTIONAL if getattr(frame, name) is not None}
        if pieces is not None:
            extra.update({f"piece_{name}": np.frombuffer(getattr(pieces, name), np.uint8) for name in PIECES},
                         **{f"{_H5}{name}": np.frombuffer(data, np.uint8) for name, data in pieces.h5.items()},
                         pieces_format=np.array(FramePieces.FORMAT))
        with atomic_path(self.path(k), keep=True) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, points=frame.points, valid=frame.valid, zncc=frame.zncc, ray_gap=frame.ray_gap,
                         reproj_px=frame.reproj_px, pixels=frame.pixels, key=np.array(inputs_key(inputs)),
                         inputs=np.array(json.dumps(inputs)), **extra)

    def load(self, k: int, inputs: dict[str, str]) -> tuple[StereoFrame | None, list[str]]:
        """Frame ``k`` as saved, if every input it was made from matches ``inputs``.

        Parameters
        ----------
        k : int
        inputs : dict
            The frame's input digests now.

        Returns
        -------
        frame : StereoFrame or None
            None when there is no file, or it was made from other inputs, or it is damaged.
        changed : list of str
            The inputs that differ (empty when there is no file).
        """
        from pcstrain.stereo.reconstruct import StereoFrame

        return self._saved(k, inputs, lambda z: StereoFrame(
            z["points"], z["valid"], z["zncc"], z["ray_gap"], z["reproj_px"], z["pixels"],
            *(z[name] if name in z.files else None for name in OPTIONAL)))

    def pieces(self, k: int, inputs: dict[str, str]) -> FramePieces | None:
        """Frame ``k``'s output pieces as saved with it, if its inputs match ``inputs`` (as in :meth:`load`)
        and the pieces are of the current :attr:`FramePieces.FORMAT`; None otherwise: they are to be made
        again."""
        def read(z) -> FramePieces | None:
            if "pieces_format" not in z.files or int(z["pieces_format"]) != FramePieces.FORMAT:
                return None
            return FramePieces(*(z[f"piece_{name}"].tobytes() for name in PIECES),
                               {name[len(_H5):]: z[name].tobytes() for name in z.files if name.startswith(_H5)})

        return self._saved(k, inputs, read)[0]

    def _saved(self, k: int, inputs: dict[str, str], read: Callable) -> tuple[object | None, list[str]]:
        """``read`` of frame ``k``'s open file if it was made from ``inputs``; else None and the inputs
        that differ (none when there is no file)."""
        path = self.path(k)
        if not path.is_file():
            return None, []
        try:
            with np.load(path) as z:
                if str(z["key"]) != inputs_key(inputs):
                    return None, changed(json.loads(str(z["inputs"])) if "inputs" in z.files else None, inputs)
                return read(z), []
        except (OSError, ValueError, KeyError):
            return None, ["a damaged frame file"]

    def remove_beyond(self, n_frames: int) -> None:
        """Frame files beyond ``n_frames`` (left by a longer earlier run) go, so the folder holds one run."""
        for path in self.folder.glob("frame_*.*"):
            stem = path.name.split(".")[0][len("frame_"):]
            if stem.isdigit() and int(stem) >= n_frames and path.suffix in (".npz", ".vtp", ".ply"):
                path.unlink(missing_ok=True)
