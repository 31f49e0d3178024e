"""Digests of what each saved frame of a reconstruction was made from, and the lock that keeps one
run per folder (the digests themselves are taken by :func:`pcstrain.pipeline.frames.frame_inputs`).

A frame file records the digests of everything that shapes it: the whole calibration
(every camera's K, distortion, pose and image size, and the cell block), the DIC
settings, mode and reference, the region of interest, the reference images' content,
and its own images' content (with ``--reference previous``, every image up to it, as
each frame is tracked from the last). A rerun reuses a frame only when all of these
match, and says which input changed for the frames it redoes.
"""
from __future__ import annotations

import hashlib
import json
import os
import socket
import time
from pathlib import Path


from pcstrain.errors import InputError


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


def digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def inputs_key(inputs: dict[str, str]) -> str:
    """One digest of a frame's inputs, stored with the frame."""
    return digest(inputs)[:32]


def changed(saved: dict[str, str] | None, now: dict[str, str]) -> list[str]:
    """Names of the inputs that differ (all of them for a file that recorded none)."""
    if saved is None:
        return ["the file's format"]
    return [name for name in now if saved.get(name) != now[name]]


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
