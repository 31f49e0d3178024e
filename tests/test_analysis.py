"""Triaxial zone strains, E_sec and nu, smoothing, and contact-patch sections and fits."""
import numpy as np
import pytest

from pcstrain.analysis.contact_patch import find_section_peaks, force_correlation, section, vertical_stiffness
from pcstrain.analysis.cylinder import secant_modulus, zone_strains
from pcstrain.io.frame_tables import read_stress_csv
from pcstrain.analysis.smoothing import averaged_precision, moving_average, noise_level
from pcstrain.analysis.strain import surface_strain
from pcstrain.errors import InputError
from pcstrain.io.tables import read_columns
from pcstrain.points import PointSeries


def _barrelled_series(axial=(0.0, -0.002, -0.004, -0.006), nu=0.3, bulge=0.0):
    """A cylinder compressed uniformly (with optional barrelling that is largest at mid-height)."""
    th, z = np.meshgrid(np.radians(np.arange(-60, 60.1, 4.0)), np.arange(0, 150.1, 3.0))
    th, z = th.ravel(), z.ravel()
    frames = []
    for ea in axial:
        er = -nu * ea + bulge * ea * np.sin(np.pi * z / 150.0) ** 2
        r = 37.5 * (1 + er)
        frames.append(np.column_stack([r * np.cos(th), r * np.sin(th), z * (1 + ea)]))
    return PointSeries.from_arrays(np.stack(frames))


def test_zone_strains_and_modulus_for_uniform_compression():
    series = _barrelled_series()
    field = surface_strain(series, "cylinder")
    zones = zone_strains(field)
    for name in ("H", "H/3"):
        z = zones[name]
        assert np.allclose(z.axial, [0, -0.002, -0.004, -0.006], atol=1e-9)
        assert np.allclose(z.axial_gauge, z.axial, atol=1e-9)
        assert np.allclose(z.radial, 0.3 * np.array([0, 0.002, 0.004, 0.006]), atol=1e-9)
        assert np.allclose(z.volumetric, (1 + z.axial) * (1 + z.radial) ** 2 - 1, atol=1e-12)
    q = np.array([0.0, 100.0, 200.0, 300.0])  # kPa
    E, nu = secant_modulus(q, zones["H/3"].axial, zones["H/3"].radial)
    assert np.isnan(E[0]) and np.allclose(E[1:], 50000.0) and np.allclose(nu[1:], 0.3)


def test_barrelling_makes_the_middle_third_bulge_more():
    field = surface_strain(_barrelled_series(nu=0.3, bulge=-0.5), "cylinder")
    zones = zone_strains(field)
    assert zones["H/3"].radial[-1] > zones["H"].radial[-1] > 0


def test_stress_csv(tmp_path):
    path = tmp_path / "stress.csv"
    path.write_text("frame,q_kpa\n0,0\n1,10\n2,20\n")
    assert read_stress_csv(path, 3).tolist() == [0, 10, 20]
    with pytest.raises(InputError, match="no stress for frame 3"):
        read_stress_csv(path, 4)
    path.write_text("frame,q_kpa\n0,0\n1,x\n")
    with pytest.raises(InputError, match="line 3: frame and q_kpa must be numbers"):
        read_stress_csv(path, 2)


def test_moving_average_buys_the_precision_it_promises():
    rng = np.random.default_rng(3)
    truth = np.linspace(0, 0.01, 4000)
    noisy = truth + rng.normal(0, 1e-4, truth.size)
    assert noise_level(noisy) == pytest.approx(1e-4, rel=0.05)
    smoothed = moving_average(noisy, 5)
    residual = np.std((smoothed - truth)[10:-10])
    assert residual == pytest.approx(float(averaged_precision(1e-4, 5)), rel=0.1)
    gap = noisy.copy()
    gap[100:110] = np.nan
    assert np.isnan(moving_average(gap, 5)[102:108]).all() and np.isfinite(moving_average(gap, 5)[100])


def test_section_peaks_and_force_correlation(tmp_path):
    g = np.mgrid[-60:60.1:1.0, 50:80.1:1.0].reshape(2, -1).T
    strain = 0.01 * np.exp(-((g[:, 0] - 20) / 8) ** 2) - 0.006 * np.exp(-((g[:, 0] + 25) / 6) ** 2)
    sec = section(g, strain, (64.0, 66.0), smooth=3)
    assert np.all(np.diff(sec.s) >= 0) and np.all((g[sec.index, 1] >= 64) & (g[sec.index, 1] <= 66))
    peaks = find_section_peaks(sec, prominence=0.002)
    assert [p.kind for p in peaks] == ["min", "max"]
    assert peaks[0].s == pytest.approx(-25, abs=1.0) and peaks[1].s == pytest.approx(20, abs=1.0)
    frames = np.arange(20)
    e = 1e-3 * frames
    force = 2.0e5 * e + 150.0
    (tmp_path / "force.csv").write_text("sample,Fz_N\n" + "".join(f"{f},{v}\n" for f, v in zip(frames, force)))
    samples, fz = read_columns(tmp_path / "force.csv", "sample")
    fit = force_correlation(e, frames, fz, samples)
    assert fit.slope == pytest.approx(2.0e5) and fit.intercept == pytest.approx(150.0) and fit.r2 == pytest.approx(1.0)
    assert vertical_stiffness([0, 1000, 2500, 4500], [0, 5, 10, 15], 5, 15) == pytest.approx(350.0)
    with pytest.raises(InputError, match="outside"):
        vertical_stiffness([0, 1], [0, 5], 2, 8)
    with pytest.raises(InputError, match="no points"):
        section(g, strain, (200.0, 210.0))
