"""pcstrain report: one self-contained page per results folder; interrupted runs are named as such."""
import numpy as np
import pandas as pd
import pytest
from PIL import Image

from pcstrain.errors import InputError
from pcstrain.render.animation import animate
from pcstrain.render.plots import field_map, histogram_plot, load_plot, quality_map, reprojection_plot
from pcstrain.report import write_report
from test_cli_calibrate import _assert_one_line_error, _run


def _picture(path):
    img = np.asarray(Image.open(path).convert("RGB"), float)
    assert img.shape[0] > 200 and img.shape[1] > 300 and img.std() > 15, path
    return img


@pytest.fixture()
def results(tmp_path):
    rng = np.random.default_rng(0)
    x, y = rng.uniform(0, 50, 400), rng.uniform(0, 30, 400)
    for k in range(3):
        field_map(x, y, (k + 1) * 1e-3 * np.sin(x / 8), tmp_path / f"map_{k}.png", "e_xx", (-3e-3, 3e-3), f"frame {k}")
    animate([tmp_path / f"map_{k}.png" for k in range(3)], tmp_path / "e_xx.gif")
    load_plot(np.array([0, 1e-3, 2e-3]), np.array([0, 1.0, 2.1]), 1000.0, 0.0, 0.99, tmp_path / "load.png", "e", "F")
    edges = np.linspace(-0.01, 0.01, 21)
    histogram_plot({"a": (edges, rng.integers(0, 50, 20))}, tmp_path / "hist.png", {"p99": 0.008})
    valid = rng.random(400) > 0.1
    quality_map(x * 20, y * 20, 0.95 + 0.05 * rng.random(400), valid, tmp_path / "quality.png", (1280, 1024))
    reprojection_plot(["v1", "v2", "v3"], np.array([0.03, 0.05, 0.04]), tmp_path / "reproj.png")
    pd.DataFrame({"frame": np.repeat([0, 1], 5), "id": np.tile(np.arange(5), 2), "e_xx": rng.normal(size=10),
                  "valid": 1}).to_csv(tmp_path / "strain.csv", index=False)
    (tmp_path / "settings.json").write_text('{"subset": 31, "step": 10}')
    return tmp_path


def test_figures_are_pictures_and_the_animation_has_every_frame(results):
    for name in ("map_0.png", "load.png", "hist.png", "quality.png", "reproj.png"):
        _picture(results / name)
    with Image.open(results / "e_xx.gif") as gif:
        assert gif.n_frames == 3
    # Same colour limits on every frame: the colour bar (right-hand strip) is identical.
    a, b = _picture(results / "map_0.png"), _picture(results / "map_2.png")
    assert np.array_equal(a[:, -60:], b[:, -60:])


def test_report_indexes_everything_in_one_page(results):
    page = write_report(results).read_text()
    assert page.count("data:image/png;base64,") == 7 and page.count("data:image/gif;base64,") == 1
    assert "strain.csv" in page and "mean e_xx" in page and "&quot;subset&quot;: 31" in page
    assert "incomplete" not in page


def test_report_names_an_interrupted_run(results):
    (results / "frames").mkdir()
    (results / "frames" / "frame_00000.npz").write_bytes(b"x")
    (results / ".points.abc.part.csv").write_text("half")
    page = write_report(results).read_text()
    assert "incomplete run: 1 frame files" in page and "unfinished temporary files" in page


def test_report_bad_input(tmp_path, capsys):
    with pytest.raises(InputError, match="nothing to report"):
        write_report(tmp_path)
    code, _, err = _run(["report", str(tmp_path / "missing")], capsys)
    _assert_one_line_error(code, err, "missing", "not a results folder")


def test_quiet_silences_the_summary(results, capsys):
    code, out, _ = _run(["--quiet", "report", str(results)], capsys)
    assert code == 0 and out == "" and (results / "report.html").is_file()
    code, out, _ = _run(["report", str(results)], capsys)
    assert code == 0 and "report.html" in out
