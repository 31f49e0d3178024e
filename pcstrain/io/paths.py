"""Output paths checked before any work: never over an input, always somewhere writable."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Mapping, Sequence

from pcstrain.errors import InputError

PathLike = str | os.PathLike


def _same(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet): compare where they would be
        return os.path.realpath(a) == os.path.realpath(b)


def _inside(path: Path, folder: Path) -> bool:
    real, top = os.path.realpath(path), os.path.realpath(folder)
    return real.startswith(top.rstrip(os.sep) + os.sep)


def _writable_folder(folder: Path, label: str) -> None:
    """``folder`` (made later if missing) can take new files; raises InputError naming it otherwise."""
    probe = folder
    while not probe.exists():
        if probe == probe.parent:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise InputError(f"{label} {folder}: {probe} is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        raise InputError(f"{label} {folder}: cannot write in {probe} ({exc.strerror})") from None


def check_outputs(outputs: Mapping[str, PathLike | None], inputs: Mapping[str, PathLike | None],
                  files: Sequence[PathLike] = (), owned: Sequence[PathLike] = (),
                  folders: Mapping[str, PathLike] | None = None) -> None:
    """Refuse, before any work, an output that would overwrite an input or cannot be written.

    Parameters
    ----------
    outputs : flag -> output file named on the command line (e.g. ``{"-o": "strain.csv"}``)
    inputs : what to name the input by (its flag) -> input file; None values are skipped
    files : further files the command writes (e.g. the ParaView index beside strain.csv)
    owned : folders whose contents the command writes (no input may live inside them)
    folders : flag -> output folder, made if missing (e.g. reconstruct's OUTDIR)

    Raises
    ------
    InputError
        An output is an input, lies in an output folder the command fills, is a folder
        where a file is wanted (or the reverse), or its folder is missing or not writable.
    """
    folders = dict(folders or {})
    named = {flag: Path(p) for flag, p in outputs.items() if p is not None}
    srcs = {flag: Path(p) for flag, p in inputs.items() if p is not None}
    for flag, out in folders.items():
        out = Path(out)
        if out.exists() and not out.is_dir():
            raise InputError(f"{flag} {out}: is a file, not a folder")
        _writable_folder(out, flag)
    label = next(iter(named), None) or next(iter(folders), "output")
    every = list(named.items()) + [(f"{label} (writes {Path(p).name})", Path(p)) for p in files]
    seen: dict[str, str] = {}
    for flag, out in every:
        if out.is_dir():
            raise InputError(f"{flag} {out}: is a folder, give a file name")
        if out.exists() and not out.is_file():
            raise InputError(f"{flag} {out}: not a regular file (a device or pipe); give a file name")
        real = os.path.realpath(out)
        if real in seen:
            raise InputError(f"{flag} {out}: the command writes this file twice ({seen[real]}); choose another name")
        seen[real] = flag
        for src_flag, src in srcs.items():
            if _same(out, src):
                raise InputError(f"{flag} {out} is also the input {src_flag}: refusing to overwrite one of the inputs")
        if not any(_inside(out, Path(f)) for f in folders.values()):
            parent = out.parent if str(out.parent) else Path(".")
            if not parent.is_dir():
                raise InputError(f"{parent}: output folder does not exist (for {flag} {out})")
            _writable_folder(parent, flag)
    for folder in owned:
        if Path(folder).exists() and not Path(folder).is_dir():
            raise InputError(f"{label} (writes {Path(folder).name}/): {folder} is a file, not a folder")
        for src_flag, src in srcs.items():
            if _inside(src, Path(folder)):
                raise InputError(f"{src_flag} {src} lies in {folder}, which this command writes: "
                                 "refusing to overwrite it")
