"""Atomic file output: write to a temporary name in the same folder, then rename.

An interrupted run therefore leaves either the previous file or nothing, never a
truncated file under the final name. Inside :func:`output_transaction` the files of a
whole command form one unit: if the command does not finish (an error, Ctrl-C,
SIGTERM), every file it wrote is removed and every file it replaced is restored.
"""
from __future__ import annotations

import contextlib
import contextvars
import os
import shutil
import signal
import tempfile
import threading
from pathlib import Path
from typing import IO, Iterator

from pcstrain import _interrupt
from pcstrain.errors import InputError


def _umask_mode() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


_FILE_MODE = _umask_mode()


class _Journal:
    """What one transaction wrote: final path -> backup of the file it replaced (None: new file)."""

    def __init__(self) -> None:
        self.files: dict[Path, Path | None] = {}
        self.folders: list[Path] = []

    def before_replace(self, path: Path) -> None:
        if path in self.files:
            return  # written earlier in this transaction: its first backup stands
        backup = None
        if path.is_file():
            fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".bak", dir=path.parent)
            os.close(fd)
            backup = Path(name)
            try:
                os.unlink(backup)
                os.link(path, backup)  # cheap, and the final name never goes missing
            except OSError:
                shutil.copy2(path, backup)
        self.files[path] = backup

    def commit(self) -> None:
        for backup in self.files.values():
            if backup is not None:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(backup)
        self.files, self.folders = {}, []  # kept: a rollback after this point has nothing to undo

    def rollback(self) -> None:
        for path, backup in reversed(self.files.items()):
            with contextlib.suppress(OSError):  # best effort: one stuck file must not keep the rest
                if backup is None:
                    os.unlink(path)
                else:
                    os.replace(backup, path)
        for folder in reversed(self.folders):
            with contextlib.suppress(OSError):
                folder.rmdir()  # only when empty: resumable files stay


_JOURNAL: contextvars.ContextVar[_Journal | None] = contextvars.ContextVar("pcstrain_output_journal", default=None)
# Final paths with an atomic write open in this context: a second one on the same path would
# race the first for the final name (and its temporary could outlive a rollback).
_OPEN: contextvars.ContextVar[frozenset[Path]] = contextvars.ContextVar("pcstrain_open_writes", default=frozenset())


@contextlib.contextmanager
def _signals_held() -> Iterator[list[int]]:
    """SIGINT and SIGTERM that arrive in this block are handled when it ends (by the handlers in
    place before it), so a rename and its record, or a commit, are never cut in two. Yields the
    list of the signals held so far."""
    pending: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield pending  # signal handlers run in the main thread only
        return
    held = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, lambda signum, frame: pending.append(signum)) for s in held}
    try:
        yield pending
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        for s in pending:
            handler = previous[s]
            if callable(handler):
                handler(s, None)
            elif handler == signal.SIG_DFL:
                signal.raise_signal(s)


@contextlib.contextmanager
def output_transaction() -> Iterator[None]:
    """Keep the files written through :func:`atomic_path` in this block only if the block completes.

    On any exception (including KeyboardInterrupt) the files written are removed, the files
    replaced are restored and the folders made by :func:`make_folder` are removed when
    empty. Files written with ``keep=True`` (resumable per-frame results) stay. Nested
    blocks join the outer one.
    """
    if _JOURNAL.get() is not None:
        yield
        return
    journal = _Journal()
    token = _JOURNAL.set(journal)
    try:
        yield
        with _signals_held() as held:  # inside the try: a signal up to the commit still rolls back
            # A signal whose raise was swallowed (in a gc callback, a __del__) fails the block here.
            _interrupt.check()
            if not held:  # else the held signal's handler runs first, as this block ends
                journal.commit()
        if journal.files:  # that handler let the block go on (an ignored signal)
            with _signals_held():
                journal.commit()
    except BaseException:
        with _signals_held():
            journal.rollback()
        raise
    finally:
        _JOURNAL.reset(token)


def make_folder(path: str | os.PathLike) -> Path:
    """``mkdir -p`` whose new folders a failed :func:`output_transaction` removes again (when empty).

    Raises
    ------
    InputError
        When the folder cannot be made (a file in the way, no permission).
    """
    path = Path(path)
    new = []
    probe = path
    while not probe.exists() and probe != probe.parent:
        new.append(probe)
        probe = probe.parent
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{path}: cannot create the output folder ({exc.strerror})") from None
    journal = _JOURNAL.get()
    if journal is not None:
        journal.folders.extend(reversed(new))
    return path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, keep: bool = False) -> Iterator[Path]:
    """A temporary path beside ``path`` (same suffix, so writers that go by extension work);
    on clean exit it replaces ``path``, on any error it is removed.

    ``keep``: the file stays even when an enclosing :func:`output_transaction` fails
    (for per-frame files a rerun resumes from).

    Raises
    ------
    InputError
        When the folder is missing or unwritable, ``path`` is not a regular file, the write
        fails, or an atomic write of the same ``path`` is already open (nested writes are refused).
    """
    path = Path(path)
    final = Path(os.path.abspath(path))
    if final in _OPEN.get():
        raise InputError(f"{path}: already being written (a nested atomic write of the same file)")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{folder}: output folder does not exist")
    if path.exists() and not path.is_file():  # never rename over a folder, a device or a pipe
        raise InputError(f"{path}: not a regular file, refusing to replace it")
    with _signals_held():  # an interrupt cannot fall between making the temporary file and its cleanup
        try:
            fd, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".part{path.suffix}", dir=folder)
        except OSError as exc:
            raise InputError(f"{folder}: cannot write here ({exc.strerror})") from None
        os.close(fd)
        tmp = Path(name)
    journal = None if keep else _JOURNAL.get()
    _OPEN.set(_OPEN.get() | {final})
    try:
        yield tmp
        os.chmod(tmp, _FILE_MODE)  # mkstemp makes 0600; results get the usual umask permissions
        with _signals_held():
            if journal is not None:
                journal.before_replace(final)
            os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        if isinstance(exc, OSError):
            raise InputError(f"{path}: write failed ({exc.strerror})") from None
        raise
    finally:
        _OPEN.set(_OPEN.get() - {final})  # not a token reset: writes may close out of order


def atomic_write(path: str | os.PathLike, data: bytes, keep: bool = False) -> None:
    """``data`` as the file ``path``, atomically (:func:`atomic_path`)."""
    with atomic_path(path, keep) as tmp:
        tmp.write_bytes(data)


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, mode: str = "w", keep: bool = False, **kwargs) -> Iterator[IO]:
    """Open a temporary file beside ``path``; on clean exit it replaces ``path``."""
    with atomic_path(path, keep) as tmp:
        with open(tmp, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
