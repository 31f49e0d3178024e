"""A SIGTERM or SIGINT whose exception is lost (raised inside a gc callback, which prints it as
"Exception ignored" and goes on) still ends the command with 128 + the signal and none of its outputs."""
import gc
import os
import signal
import sys

import cv2
import numpy as np
import pytest

import pcstrain.io.dic_table as dic_table
from pcstrain import _interrupt
from pcstrain.cli import main
from pcstrain._atomic import atomic_open, output_transaction


@pytest.fixture
def signal_in_gc_callback(monkeypatch):
    """``arm(sig)``: the next garbage collection's callback sends this process ``sig``, so the handler
    runs (and raises) inside the callback; ``lost`` collects the exceptions the callback dropped."""
    armed, lost = [], []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: lost.append(u.exc_type))

    def callback(phase, info):
        if phase == "start" and armed:
            os.kill(os.getpid(), armed.pop())
            for _ in range(100):  # bytecodes for the interpreter to run the handler at, still in here
                pass

    gc.callbacks.append(callback)
    yield armed.append, lost
    gc.callbacks.remove(callback)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_lost_in_gc_callback_still_interrupts(sig, tmp_path, capsys, monkeypatch, signal_in_gc_callback):
    arm, lost = signal_in_gc_callback
    rng = np.random.default_rng(0)
    img = cv2.GaussianBlur((rng.random((64, 64)) * 255).astype(np.uint8), (0, 0), 1.5)
    cv2.imwrite(str(tmp_path / "ref.png"), img)
    cv2.imwrite(str(tmp_path / "cur.png"), np.roll(img, 1, axis=1))
    out = tmp_path / "o.csv"
    write = dic_table.write_dic_csv

    def write_then_collect(result, path):  # the table is in place, then a collection runs the callback
        write(result, path)
        assert out.exists()
        arm(sig)
        gc.collect()

    monkeypatch.setattr(dic_table, "write_dic_csv", write_then_collect)
    code = 0
    try:
        main(["--quiet", "dic", str(tmp_path / "ref.png"), str(tmp_path / "cur.png"), "-o", str(out),
              "--subset", "15", "--step", "16"])
    except SystemExit as exc:
        code = exc.code
    err = capsys.readouterr().err
    assert [t.__name__ for t in lost] == ["Interrupted"]  # the handler's raise was indeed lost
    assert code == 128 + sig and f"interrupted by {signal.Signals(sig).name}" in err, (code, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cur.png", "ref.png"]
    assert _interrupt.pending() is None  # nothing left over to stop a later command


def test_recorded_signal_fails_the_transaction(tmp_path):
    """The library's own check: a transaction that ends after a recorded signal keeps none of its files."""
    with pytest.raises(_interrupt.Interrupted):
        with output_transaction():
            with atomic_open(tmp_path / "a.txt") as fh:
                fh.write("a")
            try:
                _interrupt.interrupt(signal.SIGTERM)
            except _interrupt.Interrupted:
                pass  # swallowed, as a gc callback would
    _interrupt.clear()
    assert list(tmp_path.iterdir()) == []


def test_a_frame_end_raises_a_lost_signal():
    """A series run checks at each frame's end (the CLI's per-frame callback): frames stop there."""
    from pcstrain.cli import _frame_done

    class Bar:
        n = 0

        def update(self, k):
            self.n += k

    bar = Bar()
    done = _frame_done(bar)
    done(1, 3)
    try:
        _interrupt.interrupt(signal.SIGTERM)
    except _interrupt.Interrupted:
        pass  # lost, as in a gc callback
    with pytest.raises(_interrupt.Interrupted):
        done(2, 3)
    _interrupt.clear()
    assert bar.n == 1
