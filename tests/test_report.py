"""pcstrain report: one self-contained page per results folder; interrupted runs are named as such."""
import shutil
import subprocess

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from pcstrain.errors import InputError
from pcstrain.render.animation import animate
from pcstrain.render.plots import field_map, histogram_plot, load_plot, quality_map, reprojection_plot
from pcstrain.pipeline.report import write_report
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
    assert "strain.csv" in page and "mean e_xx" in page
    assert "<h2 id=\"s" in page and "<figcaption>" in page and "<pre>" not in page
    # The run's settings as a table of fields, first of the JSON files.
    assert "Run settings (settings.json)" in page and "<tr><th>subset</th><td>31</td></tr>" in page
    assert "incomplete" not in page and "Not shown" not in page


def test_report_renders_notes_as_html_tables(results):
    (results / "report.md").write_text("# Demo\n\n| zone | axial |\n|---|---|\n| H | -0.00500 |\n\n"
                                       "![load](load.png) ![gone](missing.png) <script>alert(1)</script>\n")
    page = write_report(results).read_text()
    assert "<h3>Demo</h3>" in page and "<th>zone</th>" in page and "<td>-0.00500</td>" in page
    # Images in the notes link to the embedded figure; a missing one is named, never a broken image.
    assert '<a href="#fig-' in page and "[image missing.png: not in this folder]" in page
    assert "<script>" not in page and page.count("<img") == 8


def test_report_survives_a_hostile_folder(results):
    (results / "fig.png").mkdir()
    (results / "dead.png").symlink_to(results / "nowhere.png")
    (results / "fake.png").write_text("not an image")
    pd.DataFrame({"frame": [0, 0, 1], "id": [0, 1, 0], "e_xx": ["1e-3", "abc", "2e-3"],
                  "label": ["a", "b", "c"]}).to_csv(results / "text.csv", index=False)
    pd.DataFrame({"name": ["left", "right"], "rms": [0.1, 0.2]}).to_csv(results / "names.csv", index=False)
    (results / "other_run").mkdir()
    field_map(np.arange(10.0), np.arange(10.0), np.zeros(10), results / "other_run" / "map_0.png", "e_xx")
    (results / "maps").mkdir()
    field_map(np.arange(10.0), np.arange(10.0), np.zeros(10), results / "maps" / "e_xx_01.png", "e_xx")
    page = write_report(results).read_text()
    assert page.count("<img") == 9  # the 8 figures of the folder and the one in maps/, not other_run's
    for skipped in ("fig.png: a folder, not an image", "dead.png: a broken symbolic link",
                    "fake.png: not a PNG or GIF image", "subfolders not part of this results folder"):
        assert skipped in page, skipped
    assert "other_run/" in page and "column e_xx: 1 of 3 values are not numbers" in page
    assert "<td>left</td>" in page


def test_report_of_a_parent_folder_embeds_only_its_own_files(results):
    parent = results.parent / f"{results.name}_parent"
    parent.mkdir()
    (parent / "run").symlink_to(results, target_is_directory=True)
    (parent / "settings.json").write_text('{"mode": "first", "cell": {"n_inside": 1.333}}')
    page = write_report(parent).read_text()
    assert "<img" not in page and "run/" in page and "<tr><th>cell.n_inside</th><td>1.333</td></tr>" in page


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


def _browser():
    return next((b for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)), None)


_CHECK = ("<script>const bad=[];addEventListener('error',e=>bad.push('error: '+(e.target.alt||e.message)),true);"
          "console.error=(...a)=>bad.push('console: '+a.join(' '));addEventListener('load',()=>{"
          "for(const i of document.images)if(!i.complete||i.naturalWidth===0)bad.push('broken image: '+i.alt);"
          "document.body.dataset.images=document.images.length;document.body.dataset.problems=JSON.stringify(bad)})"
          "</script>")


@pytest.mark.skipif(_browser() is None, reason="no Chromium installed")
def test_report_in_a_real_browser(results, tmp_path_factory):
    """The page loads in headless Chromium: no console errors, every image decodes, the page is not blank."""
    (results / "report.md").write_text("# Demo\n\n| zone | axial |\n|---|---|\n| H | -0.00500 |\n\n![load](load.png)\n")
    page = write_report(results)
    profile = tmp_path_factory.mktemp("chromium")
    flags = [_browser(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
             "--no-first-run", f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0"]
    shot = profile / "page.png"
    run = subprocess.run(flags + ["--window-size=1200,2400", f"--screenshot={shot}", page.as_uri()],
                         capture_output=True, text=True, timeout=120)
    assert shot.is_file(), run.stderr[-2000:]
    assert "CONSOLE" not in run.stderr, [line for line in run.stderr.splitlines() if "CONSOLE" in line]
    img = np.asarray(Image.open(shot).convert("L"), float)
    assert img.std() > 20 and np.mean(img < 200) > 0.05  # text, tables and figures, not a blank page
    # The same page with a probe that records failed loads and console errors, read back from the DOM.
    probe = profile / "probe.html"
    probe.write_text(page.read_text().replace("<head>", "<head>" + _CHECK, 1))
    dom = subprocess.run(flags + ["--dump-dom", probe.as_uri()], capture_output=True, text=True, timeout=120).stdout
    assert 'data-images="8"' in dom and "data-problems=\"[]\"" in dom, dom[-3000:]
