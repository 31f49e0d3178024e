"""A reconstruction run's state: its settings (:class:`RunSettings`), its saved frames
(:class:`FrameStore`), what each was made from, and the lock that keeps one run per folder.

A frame file records the digests of everything that shapes it: the whole calibration
(every camera's K, distortion, pose and image size, and the cell block), the DIC
settings, mode and reference, the region of interest, the reference images' content,
and its own images' content (with ``--reference previous``, every image up to it, as
each frame is tracked from the last). A rerun reuses a frame only when all of these
match, and says which input changed for the frames it redoes.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import numpy as np

from pcstrain._atomic import atomic_path
from pcstrain.errors import InputError

if TYPE_CHECKING:
    from pcstrain.camera.rig import Rig
    from pcstrain.dic.engine import DICSettings
    from pcstrain.stereo.reconstruct import StereoFrame


#: Matching modes: subset DIC, target dots by blob centroid, target dots by blob-guided DIC.
MODES = ("dic", "ptv", "hybrid")
#: What each frame is matched against: frame 0, or the previous frame (tracked).
REFERENCES = ("first", "previous")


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
        One of :data:`REFERENCES`; ``previous`` applies to mode ``dic``.

    Raises
    ------
    InputError
        On an unknown ``mode`` or ``reference``, ``reference`` previous with target dots, or ``workers`` < 1.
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
        if self.reference == "previous" and self.mode != "dic":
            raise InputError("`reference` previous applies to `mode` dic (target dots are tracked frame to frame anyway)")
        if self.workers < 1:
            raise InputError(f"`workers` {self.workers}: must be at least 1")
        self.outdir = Path(self.outdir)
        self.store = FrameStore(self.outdir)

    def tick(self, k: int) -> None:
        """Frame ``k`` is done."""
        if self.progress:
            self.progress(k, len(self.frames) - 1)


def file_digest(path: str | os.PathLike) -> str:
    """SHA-256 of a file's bytes (hex).

    Raises
    ------
    InputError
        When the file cannot be read.
    """
    h = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            for block in iter(lambda: fh.read(1 << 20), b""):
                h.update(block)
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    return h.hexdigest()


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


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

    cal, roi, previous = rig_to_dict(job.rig), job.roi, job.reference == "previous"
    shared = {
        "pcstrain": __version__,
        "calibration": _digest({k: cal.get(k) for k in ("cameras", "cell")}),
        "settings": _digest({"dic": dataclasses.asdict(job.settings), "mode": job.mode, "reference": job.reference}),
        "roi": "none" if roi is None else _digest([list(roi.shape), hashlib.sha256(np.packbits(roi)).hexdigest()]),
    }
    images = [_digest([file_digest(p) for p in cams]) for cams in job.frames]
    out = []
    chain = images[0]
    for k, own in enumerate(images):
        chain = _digest([chain, own]) if previous and k else chain
        out.append({**shared, "reference images": images[0], "images": chain if previous else own})
    return out


def inputs_key(inputs: dict[str, str]) -> str:
    """One digest of a frame's inputs, stored with the frame."""
    return _digest(inputs)[:32]


def changed(saved: dict[str, str] | None, now: dict[str, str]) -> list[str]:
    """Names of the inputs that differ (all of them for a file that recorded none)."""
    if saved is None:
        return ["the file's format"]
    return [name for name in now if saved.get(name) != now[name]]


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

    def save(self, k: int, frame: StereoFrame, inputs: dict[str, str]) -> None:
        """Write frame ``k`` atomically; the file stays when the run is interrupted (a rerun resumes).

        Parameters
        ----------
        k : int
        frame : StereoFrame
        inputs : dict
            The frame's input digests (one of :func:`frame_inputs`).
        """
        with atomic_path(self.path(k), keep=True) as tmp:
            with open(tmp, "wb") as fh:
                np.savez(fh, points=frame.points, valid=frame.valid, zncc=frame.zncc, ray_gap=frame.ray_gap,
                         reproj_px=frame.reproj_px, pixels=frame.pixels, key=np.array(inputs_key(inputs)),
                         inputs=np.array(json.dumps(inputs)))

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

        path = self.path(k)
        if not path.is_file():
            return None, []
        try:
            with np.load(path) as z:
                if str(z["key"]) != inputs_key(inputs):
                    return None, changed(json.loads(str(z["inputs"])) if "inputs" in z.files else None, inputs)
                return StereoFrame(z["points"], z["valid"], z["zncc"], z["ray_gap"], z["reproj_px"], z["pixels"]), []
        except (OSError, ValueError, KeyError):
            return None, ["a damaged frame file"]

    def remove_beyond(self, n_frames: int) -> None:
        """Frame files beyond ``n_frames`` (left by a longer earlier run) go, so the folder holds one run."""
        for path in self.folder.glob("frame_*.*"):
            stem = path.name.split(".")[0][len("frame_"):]
            if stem.isdigit() and int(stem) >= n_frames and path.suffix in (".npz", ".vtp", ".ply"):
                path.unlink(missing_ok=True)


class OutdirLock:
    """An exclusive lock on an output folder for the length of a run.

    The lock is ``OUTDIR/.pcstrain.lock``, held with ``flock`` (released by the kernel
    when its process dies, so a lock left by a killed run is simply taken over) and
    naming its holder's pid and host for the message another run gets.
    """

    NAME = ".pcstrain.lock"

    def __init__(self, outdir: str | os.PathLike) -> None:
        self.path = Path(outdir) / self.NAME
        self.fd: int | None = None

    def __enter__(self) -> "OutdirLock":
        import fcntl

        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise InputError(f"{self.path.parent}: cannot write in the output folder ({exc.strerror})") from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = os.read(fd, 4096).decode(errors="replace").strip()
                os.close(fd)
                raise InputError(f"{self.path.parent}: another pcstrain run is writing here ({holder or 'unknown'}); "
                                 "wait for it to end or choose another output folder") from None
            # The holder before us may have removed the file after we opened it: lock the file that is there.
            try:
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        os.ftruncate(fd, 0)
        os.write(fd, f"pid {os.getpid()} on host {socket.gethostname()}, since "
                     f"{time.strftime('%Y-%m-%d %H:%M:%S')}\n".encode())
        self.fd = fd
        return self

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            self.path.unlink(missing_ok=True)
            os.close(self.fd)
            self.fd = None
