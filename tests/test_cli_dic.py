import cv2
import numpy as np
import pandas as pd
import pytest

from pcstrain.synth.speckle import Speckle, render_speckle

from test_cli_calibrate import _assert_one_line_error, _run


@pytest.fixture(scope="module")
def pair(tmp_path_factory):
    folder = tmp_path_factory.mktemp("dic")
    sp = Speckle.random(320, 240, seed=2)
    ref = render_speckle(sp, 320, 240, rng=np.random.default_rng(0))
    cur = render_speckle(sp, 320, 240, lambda x, y: (x - 1.3, y - 0.4), rng=np.random.default_rng(1))
    cv2.imwrite(str(folder / "ref.png"), ref)
    cv2.imwrite(str(folder / "cur.tif"), (cur.astype(np.uint16) * 257))  # 16-bit input
    cv2.imwrite(str(folder / "colour.png"), cv2.cvtColor(cur, cv2.COLOR_GRAY2BGR))
    return folder


def test_dic_csv(pair, tmp_path, capsys):
    out = tmp_path / "out.csv"
    code, stdout, _ = _run(["dic", str(pair / "ref.png"), str(pair / "colour.png"), "-o", str(out), "--step", "15"], capsys)
    assert code == 0 and "points valid" in stdout
    df = pd.read_csv(out)
    assert list(df.columns) == ["x", "y", "u", "v", "exx", "eyy", "exy", "zncc", "valid"]
    ok = df[df.valid == 1]
    assert len(ok) == len(df) > 100
    assert np.allclose(ok.u, 1.3, atol=0.01) and np.allclose(ok.v, 0.4, atol=0.01)
    assert (ok.zncc > 0.99).all()


def test_dic_16_bit_and_second_order(pair, tmp_path, capsys):
    ref16 = tmp_path / "ref16.tif"
    cv2.imwrite(str(ref16), cv2.imread(str(pair / "ref.png"), cv2.IMREAD_GRAYSCALE).astype(np.uint16) * 257)
    out = tmp_path / "o.csv"
    code, _, _ = _run(["dic", str(ref16), str(pair / "cur.tif"), "-o", str(out), "--order", "2", "--roi", "30,30,290,210"],
                      capsys)
    assert code == 0
    df = pd.read_csv(out)
    assert np.allclose(df.u, 1.3, atol=0.01)


@pytest.mark.parametrize("args, needle", [
    (["--roi", "0,0,5000,10"], "--roi"),
    (["--roi", "1,2,3"], "--roi"),
    (["--subset", "300"], "--subset 300"),
    (["--subset", "30"], "odd"),
    (["--order", "3"], "--order 3"),
])
def test_dic_bad_options(pair, tmp_path, capsys, args, needle):
    code, _, err = _run(["dic", str(pair / "ref.png"), str(pair / "colour.png"), "-o", str(tmp_path / "o.csv"), *args],
                        capsys)
    _assert_one_line_error(code, err, needle)
    assert not (tmp_path / "o.csv").exists()


def test_dic_bad_images(pair, tmp_path, capsys):
    broken = tmp_path / "broken.png"
    broken.write_bytes((pair / "ref.png").read_bytes()[:200])
    code, _, err = _run(["dic", str(pair / "ref.png"), str(broken), "-o", str(tmp_path / "o.csv")], capsys)
    _assert_one_line_error(code, err, "broken.png")
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.zeros((100, 100), np.uint8))
    code, _, err = _run(["dic", str(pair / "ref.png"), str(small), "-o", str(tmp_path / "o.csv")], capsys)
    _assert_one_line_error(code, err, "small.png", "100x100")
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    code, _, err = _run(["dic", str(empty), str(small), "-o", str(tmp_path / "o.csv")], capsys)
    _assert_one_line_error(code, err, "empty.png", "empty file")


@pytest.fixture(scope="module")
def wide_pair(tmp_path_factory):
    folder = tmp_path_factory.mktemp("wide")
    sp = Speckle.random(640, 480, seed=5)
    cv2.imwrite(str(folder / "ref.png"), render_speckle(sp, 640, 480, rng=np.random.default_rng(0)))
    cv2.imwrite(str(folder / "cur.png"), render_speckle(sp, 640, 480, lambda x, y: (x - 0.6, y + 0.3),
                                                        rng=np.random.default_rng(1)))
    return folder


def _reads_and_engine_inputs(monkeypatch):
    """Records the images read and whether the engine is given a map to prepare and to match, in order."""
    from pcstrain.dic.engine import Reference
    from pcstrain.io import images

    seen = []
    read, prepare, match = images.read_grey, Reference.prepare.__func__, Reference.match
    monkeypatch.setattr(images, "read_grey", lambda path, *a, **k: seen.append(("read", path.name)) or
                        read(path, *a, **k))
    monkeypatch.setattr(Reference, "prepare", classmethod(lambda cls, image, *a, **k: seen.append(
        ("prepare", isinstance(image, np.memmap))) or prepare(cls, image, *a, **k)))
    monkeypatch.setattr(Reference, "match", lambda self, current, *a, **k: seen.append(
        ("match", isinstance(current, np.memmap))) or match(self, current, *a, **k))
    return seen


@pytest.mark.parametrize("roi, mapped", [("300,200,379,259", True), ("20,20,619,459", False)])
def test_dic_of_a_small_roi_in_a_large_image_reads_it_from_a_map_with_the_same_results(
        wide_pair, tmp_path, capsys, monkeypatch, roi, mapped):
    from pcstrain.pipeline import pair_dic

    outputs = {}
    for limit in (0, 2**40):  # every image large, then none
        monkeypatch.setattr(pair_dic, "MAP_BYTES", limit)
        seen = _reads_and_engine_inputs(monkeypatch)
        out = tmp_path / f"o{limit}.csv"
        code, _, _ = _run(["dic", str(wide_pair / "ref.png"), str(wide_pair / "cur.png"), "-o", str(out),
                           "--roi", roi, "--step", "8"], capsys)
        assert code == 0
        # Mapped only where the image is large against the ROI's box (over 4x its area); in memory, the
        # current image is read once the reference is prepared (and freed): one full image at a time.
        if mapped and limit == 0:
            assert seen == [("read", "ref.png"), ("read", "cur.png"), ("prepare", True), ("match", True)]
        else:
            assert seen == [("read", "ref.png"), ("prepare", False), ("read", "cur.png"), ("match", False)]
        outputs[limit] = out.read_bytes()
    assert outputs[0] == outputs[2**40]
    df = pd.read_csv(tmp_path / "o0.csv")
    assert len(df) > 20 and df.valid.all() and np.allclose(df.u, 0.6, atol=0.02)
