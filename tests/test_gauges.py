"""Virtual gauges: strain-window filters, extensometers and point inspectors on exact fields."""
import numpy as np
import pytest

from pcstrain.analysis.gauges import extensometer, inspect_point, strain_window
from pcstrain.analysis.strain import surface_strain
from pcstrain.errors import InputError
from pcstrain.points import PointSeries


@pytest.fixture(scope="module")
def graded():
    """A 2 mm grid stretched along x with a strain growing linearly in x: e_xx = G x (x from 0 to 60 mm)."""
    gx, gy = np.meshgrid(np.arange(31) * 2.0, np.arange(21) * 2.0)
    ref = np.column_stack([gx.ravel(), gy.ravel(), np.zeros(gx.size)])
    G = 2e-4
    cur = ref + np.column_stack([0.5 * G * ref[:, 0] ** 2, np.zeros((len(ref), 2))])
    shift = ref + [0.1, -0.2, 0.3]
    series = PointSeries.from_arrays(np.stack([ref, shift, cur]))
    return surface_strain(series, "plane"), G


def _linear(field, G):
    """The field with every strain component set to exactly G x (frame 0 and 1: zero)."""
    from dataclasses import replace

    values = np.zeros_like(field.values)
    values[2] = (G * field.positions[0, :, 0])[:, None]
    return replace(field, values=values)


def test_polynomial_window_keeps_a_linear_gradient_and_averages_noise(graded):
    field, G = graded
    x, y = field.positions[0, :, 0], field.positions[0, :, 1]
    lin = _linear(field, G)
    filt = strain_window(lin.positions[0], lin.values, "polynomial", 25)
    assert "25 points" in filt.description
    # A first-order window passes a linear field unchanged, edges and corners included.
    assert np.max(np.abs(filt.values[2] - lin.values[2])) < 1e-12
    # White noise on the strains: the window brings it down by about sqrt(25 / 3).
    rng = np.random.default_rng(0)
    lin.values[2] += rng.normal(0, 1e-4, lin.values[2].shape)
    out = strain_window(lin.positions[0], lin.values, "polynomial", 25).values[2]
    inner = (x > 10) & (x < 50) & (y > 10) & (y < 30)
    assert np.std(out[inner] - (G * x[inner])[:, None]) < 0.45e-4


def test_gaussian_window_is_a_weighted_mean(graded):
    field, G = graded
    lin = _linear(field, G)
    filt = strain_window(lin.positions[0], lin.values, "gaussian", 3.0)
    assert "sigma 3 mm" in filt.description
    x, y = field.positions[0, :, 0], field.positions[0, :, 1]
    inner = (x >= 10) & (x <= 50) & (y >= 10) & (y <= 30)  # symmetric neighbourhoods: a linear field is kept
    assert np.max(np.abs(filt.values[2, inner] - (G * x[inner])[:, None])) < 1e-12
    # At the edge the window is one-sided: the mean leans inwards (why the polynomial window exists).
    assert np.all(filt.values[2, x == 0] > G * 1.0)
    # A lost point gets no strain and shifts no neighbour's.
    lin.values[:, 5] = np.nan
    again = strain_window(lin.positions[0], lin.values, "gaussian", 3.0).values
    assert np.all(np.isnan(again[:, 5])) and np.all(np.isfinite(again[2, inner]))


def test_extensometer_and_inspector(graded):
    field, G = graded
    ids = field.ids
    a = ids[np.flatnonzero((field.positions[0, :, 0] == 10) & (field.positions[0, :, 1] == 20))[0]]
    b = ids[np.flatnonzero((field.positions[0, :, 0] == 50) & (field.positions[0, :, 1] == 20))[0]]
    length, strain = extensometer(field.ids, field.positions, a, b)
    assert length[0] == pytest.approx(40.0) and strain[1] == pytest.approx(0.0, abs=1e-12)
    # u = G x^2 / 2: the gauge reads the mean strain between its points, G (x_a + x_b) / 2.
    assert strain[2] == pytest.approx(G * 30.0, rel=1e-9)
    disp, e = inspect_point(field.ids, field.positions, field.values, b)
    assert np.allclose(disp[1], [0.1, -0.2, 0.3]) and disp[2, 0] == pytest.approx(0.5 * G * 50 ** 2)
    assert e.shape == (3, len(field.names)) and e[1, 0] == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(InputError, match="id 99999"):
        extensometer(field.ids, field.positions, a, 99999)
    with pytest.raises(InputError, match="two different"):
        extensometer(field.ids, field.positions, a, a)
    with pytest.raises(InputError, match="at least 3"):
        strain_window(field.positions[0], field.values, "polynomial", 2)
    with pytest.raises(InputError, match="choose gaussian or polynomial"):
        strain_window(field.positions[0], field.values, "median", 5)


def test_gauge_cli(graded, tmp_path, capsys):
    import json

    import pandas as pd

    from pcstrain.io.strain_table import write_strain_csv
    from test_cli_calibrate import _assert_one_line_error, _run

    field, G = graded
    strain = tmp_path / "strain.csv"
    write_strain_csv(field, strain)
    a, b = int(field.ids[320]), int(field.ids[330])
    out = tmp_path / "g"
    code, stdout, err = _run(["gauge", "--strain", str(strain), "-o", str(out), "--window", "polynomial:9",
                              "--extensometer", f"{a}:{b}", "--inspect", str(b)], capsys)
    assert code == 0, err
    assert "polynomial strain window over 9 points" in stdout
    info = json.loads((out / "gauges.json").read_text())
    assert info["window"]["kind"] == "polynomial" and info["window"]["size"] == 9
    ext = pd.read_csv(out / "extensometers.csv")
    x = field.positions[0, [320, 330], 0]
    assert ext.strain.iloc[-1] == pytest.approx(G * x.mean(), rel=1e-6)
    ins = pd.read_csv(out / "inspect.csv")
    assert list(ins.columns) == ["frame", "id", "dX", "dY", "dZ", "e_xx", "e_yy", "e_xy"]
    assert ins.dX.iloc[1] == pytest.approx(0.1)
    win = pd.read_csv(out / "strain_window.csv")
    assert len(win) == field.values.shape[0] * field.values.shape[1]
    assert (out / "extensometers.png").is_file() and (out / "inspect.png").is_file()
    for bad, what in ((["--window", "median:3"], "--window"), (["--extensometer", "1-2"], "--extensometer"),
                      (["--inspect", "999999"], "999999"), ([], "--window, --extensometer or --inspect")):
        code, _, err = _run(["gauge", "--strain", str(strain), "-o", str(tmp_path / "bad")] + bad, capsys)
        _assert_one_line_error(code, err, what)
    assert not (tmp_path / "bad" / "gauges.json").exists()
