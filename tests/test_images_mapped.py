"""Decoded images held in an unnamed temporary file, mapped read-only."""
import tempfile

import numpy as np
import pytest

from pcstrain.errors import InputError
from pcstrain.io.images import mapped_copy


def test_a_mapped_copy_is_the_image_read_only_and_leaves_no_file(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # as TMPDIR would
    img = np.random.default_rng(0).integers(0, 65536, (123, 457), dtype=np.uint16)
    mapped = mapped_copy(img, "frame.png")
    assert isinstance(mapped, np.memmap) and mapped.dtype == img.dtype and (mapped == img).all()
    # Nameless from the start: nothing to remove when the process is killed.
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError):
        mapped[0, 0] = 1
    want = img.copy()
    del img
    assert (mapped == want).all()


def test_a_full_temporary_folder_is_refused_naming_the_image(monkeypatch):
    # /dev/full: every write fails with ENOSPC, as on a full disk.
    monkeypatch.setattr(tempfile, "TemporaryFile", lambda *a, **k: open("/dev/full", "w+b"))
    with pytest.raises(InputError, match=r"ref\.png: .*100 MB .*No space left on device.*TMPDIR"):
        mapped_copy(np.zeros((10240, 10240), np.uint8), "ref.png")
