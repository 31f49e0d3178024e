"""Atomic writes: a nested write of the same file is refused and leaves nothing behind."""
import pytest

from pcstrain._atomic import atomic_open, atomic_path, output_transaction
from pcstrain.errors import InputError


def test_nested_atomic_write_of_same_path_is_refused(tmp_path):
    out = tmp_path / "series.h5"
    out.write_text("previous")
    with output_transaction():
        with atomic_path(out) as tmp:
            tmp.write_text("outer")
            with pytest.raises(InputError, match="series.h5: already being written"):
                with atomic_open(tmp_path / "." / "series.h5") as fh:  # same file, spelled differently
                    fh.write("inner")
    assert out.read_text() == "outer"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["series.h5"]  # no temporary, no backup left


def test_sequential_and_interleaved_writes_still_work(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    ca, cb = atomic_open(a), atomic_open(b)
    fa = ca.__enter__()
    fb = cb.__enter__()
    fa.write("a")
    fb.write("b")
    ca.__exit__(None, None, None)  # closed out of order: b's guard must not be lost or a's kept
    with pytest.raises(InputError, match="already being written"):
        with atomic_open(b):
            pass
    cb.__exit__(None, None, None)
    with atomic_open(a) as fh:  # the same path again, once the first write is over
        fh.write("a2")
    assert a.read_text() == "a2" and b.read_text() == "b"
