"""Triaxial zones: gauge strain and zone means over fixed material points, the radial estimators, smoothing."""
import numpy as np
import pytest

from pcstrain.analysis.cylinder import parse_zones, zone_strains, zone_strains_of
from pcstrain.analysis.strain import surface_strain
from pcstrain.errors import InputError
from pcstrain.points import PointSeries

AXIAL = np.array([0.0, -0.002, -0.004, -0.006, -0.008])


def _compressed(nu=0.3, barrel=0.0, shift=(0.0, 0.0, 0.0), coarse=False):
    """A 120 degree arc of a cylinder compressed in steps; ``barrel`` adds radial strain largest at mid-height."""
    d_th, d_z = (8.0, 6.0) if coarse else (4.0, 3.0)
    th, z = np.meshgrid(np.radians(np.arange(-60, 60.1, d_th)), np.arange(0, 150.1, d_z))
    th, z = th.ravel(), z.ravel()
    frames = []
    for ea in AXIAL:
        r = 37.5 * (1 - nu * ea - barrel * ea * np.sin(np.pi * z / 150.0) ** 2)
        frames.append(np.column_stack([r * np.cos(th), r * np.sin(th), z * (1 + ea)]) + shift)
    return np.stack(frames), z


def test_gauge_is_the_same_material_points_when_a_point_is_lost():
    pos, z = _compressed()
    lost = np.flatnonzero(z == 150.0)[3]  # one point of the top gauge band, lost in frame 2 only
    valid = np.ones(pos.shape[:2], bool)
    valid[2, lost] = False
    zones = zone_strains(surface_strain(PointSeries.from_arrays(pos, valid=valid), "cylinder"))
    for z_ in zones.values():
        assert np.abs(z_.axial_gauge - AXIAL).max() < 1e-12
        assert np.abs(z_.axial - AXIAL).max() < 1e-9
    assert zones["H"].n_points[0] == zones["H"].n_points[2] == pos.shape[1] - 1


def test_zone_means_do_not_jump_when_a_point_is_lost():
    pos, z = _compressed(barrel=0.5)
    field = surface_strain(PointSeries.from_arrays(pos), "cylinder")
    inside = (z >= 50) & (z <= 100)
    lost = np.flatnonzero(inside)[len(np.flatnonzero(inside)) // 2]
    valid = np.ones(pos.shape[:2], bool)
    valid[2, lost] = False
    holed = zone_strains(surface_strain(PointSeries.from_arrays(pos, valid=valid), "cylinder"))["H/3"]
    # The same material set with every frame intact: only the lost point's neighbours differ, and only in frame 2.
    keep = np.isfinite(field["e_axial"]).all(axis=0)
    keep[lost] = False
    mids = (z >= 50 - 1e-9) & (z <= 100 + 1e-9) & keep
    for got, comp in ((holed.radial, "e_radial"), (holed.axial, "e_axial")):
        want = field[comp][:, mids].mean(axis=1)
        assert np.abs(got - want)[[0, 1, 3, 4]].max() < 1e-12
        # A per-frame mean over whichever points are valid would move frame 2 by about (e_p - mean) / n.
        assert abs(got[2] - want[2]) < 0.1 * abs(field[comp][2, lost] - want[2]) / mids.sum() + 1e-9
    assert holed.radial[-1] > 0.3 * 0.008


def test_hoop_radial_strain_ignores_a_rigid_shift_that_the_reference_axis_reads_as_strain():
    pos, _ = _compressed(shift=(0.0, 0.0, 0.0))
    pos[1:] += [0.5, 0.0, 0.0]  # a rigid shift towards the side the arc faces
    series = PointSeries.from_arrays(pos)
    hoop = zone_strains(surface_strain(series, "cylinder"))["H/3"]
    assert np.abs(hoop.radial + 0.3 * AXIAL).max() < 1e-9
    fixed = zone_strains(surface_strain(series, "cylinder", radial="axis", axis="reference"))["H/3"]
    assert np.abs(fixed.radial + 0.3 * AXIAL)[1:].min() > 0.005
    with pytest.raises(InputError, match="applies to `radial` axis"):
        surface_strain(series, "cylinder", axis="reference")


def test_zone_parsing_and_refusals():
    assert parse_zones("H=0:1,mid=1/3:2/3") == {"H": (0.0, 1.0), "mid": (1 / 3, 2 / 3)}
    for bad in ("H=0:1,H=0:0.5", "x=0.5:0.2", "x=0:1.5", "x", "x=a:b", "x=0:1/0"):
        with pytest.raises(InputError, match="`zones`"):
            parse_zones(bad)
    pos, _ = _compressed()
    e = np.zeros(pos.shape[:2])
    for f in range(3):  # a third of the points lost in each of three frames, a different third each time
        e[1 + f, f::3] = np.nan
    with pytest.raises(InputError, match="zone H: none of its"):
        zone_strains_of(pos, e, e, e)


def _strain_csv(tmp_path, pos, valid=None, name="strain.csv"):
    from pcstrain.io.strain_table import write_strain_csv

    series = PointSeries.from_arrays(pos, valid=valid)
    path = tmp_path / name
    write_strain_csv(surface_strain(series, "cylinder"), path)
    return path


def test_triaxial_command_zones_table1_global(tmp_path, capsys):
    import pandas as pd

    from test_cli_calibrate import _assert_one_line_error, _run

    pos, z = _compressed(coarse=True)
    valid = np.ones(pos.shape[:2], bool)
    valid[3, np.flatnonzero(z == 0.0)[:4]] = False  # bottom band points lost in one frame
    path = _strain_csv(tmp_path, pos, valid)
    q = 60_000.0 * -AXIAL  # kPa: E = 60 MPa
    (tmp_path / "q.csv").write_text("frame,q_kpa\n" + "".join(f"{k},{v}\n" for k, v in enumerate(q)))
    H0 = 150.0
    ram = -AXIAL * H0
    (tmp_path / "g.csv").write_text("frame,ram_mm,dvol_mm3\n" + "".join(f"{k},{v},0\n" for k, v in enumerate(ram)))
    out = tmp_path / "zones.csv"
    code, stdout, _ = _run(["triaxial", "--strain", str(path), "-o", str(out), "--zones", "H=0:1,H/3=1/3:2/3,top=0.8:1",
                            "--stress", str(tmp_path / "q.csv"), "--global", str(tmp_path / "g.csv"),
                            "--height", str(H0), "--e-at", "0.003", "--nu-at", "0.003"], capsys)
    assert code == 0 and "zones.csv" in stdout
    df = pd.read_csv(out)
    assert list(df.columns) == ["frame", "zone", "e_axial", "e_circ", "e_radial", "e_vol", "e_axial_gauge", "n_points",
                                "e_radial_fit", "e_axial_fit", "fit_rms_mm", "E_sec_mpa", "nu"]
    assert sorted(df.zone.unique()) == ["H", "H/3", "global", "top"]
    img = df[df.zone != "global"]
    truth = AXIAL[img.frame.to_numpy()]
    assert np.abs(img.e_axial_gauge - truth).max() < 1e-12 and np.abs(img.e_axial - truth).max() < 1e-9
    assert np.abs(img.e_radial + 0.3 * truth).max() < 1e-9
    # From the positions strain.csv holds (rounded to 1e-7 mm): exact to that.
    assert np.abs(img.e_radial_fit + 0.3 * truth).max() < 1e-8 and np.abs(img.e_axial_fit - truth).max() < 1e-8
    assert df[df.zone == "global"].e_radial_fit.isna().all()
    later = df[df.frame > 0]
    assert np.allclose(later.E_sec_mpa, 60.0, rtol=1e-6)
    assert np.allclose(later[later.zone != "global"].nu, 0.3, atol=1e-6)
    g = df[df.zone == "global"]
    assert np.allclose(g.e_axial, AXIAL) and np.allclose(g.e_vol, 0) and np.allclose(g.nu[1:], 0.5, atol=5e-3)
    t1 = pd.read_csv(tmp_path / "zones_table1.csv")
    assert t1.zone.tolist() == ["H", "H/3", "top", "global"]
    assert np.allclose(t1["E_sec_mpa_at_0.003"], 60.0) and np.allclose(t1["nu_at_0.003"][:3], 0.3)
    assert (tmp_path / "zones_modulus.png").stat().st_size > 10_000
    # Refusals: the output over an input, a malformed zone, --global without the height.
    for args, what in ((["-o", str(path)], "one of the inputs"), (["-o", str(out), "--zones", "mid=0.7:0.2"], "--zones"),
                       (["-o", str(out), "--global", str(tmp_path / "g.csv")], "--height")):
        code, _, err = _run(["triaxial", "--strain", str(path), *args], capsys)
        _assert_one_line_error(code, err, what)


def test_static_series_precision_and_smoothing(tmp_path, capsys):
    import pandas as pd

    from pcstrain.analysis.precision import static_precision
    from pcstrain.analysis.smoothing import smooth_series
    from test_cli_calibrate import _run

    pos, _ = _compressed(coarse=True)
    rng = np.random.default_rng(2)
    sigma = 0.002
    static = pos[0][None] + rng.normal(0, sigma, (25, *pos.shape[1:]))
    series = PointSeries.from_arrays(static)
    zones = zone_strains(surface_strain(series, "cylinder"))
    report = {p.zone: p for p in static_precision(series.positions, zones, 5)}
    # 3-D scatter of a point with 0.002 mm per coordinate: sqrt(3) sigma, and sqrt(5) less after 5 frames.
    assert report["H"].point_mm == pytest.approx(np.sqrt(3) * sigma, rel=0.05)
    assert report["H"].point_mm_averaged == pytest.approx(np.sqrt(3) * sigma / np.sqrt(5), rel=0.15)
    assert report["H/3"].strain_averaged["e_axial"] < 0.6 * report["H/3"].strain["e_axial"]
    smoothed = smooth_series(series, 5)
    assert np.std(smoothed.positions[5:-5] - pos[0]) == pytest.approx(sigma / np.sqrt(5), rel=0.1)
    assert np.array_equal(smoothed.positions[0], series.positions[0])  # the reference stays itself
    path = _strain_csv(tmp_path, static)
    code, _, _ = _run(["triaxial", "--strain", str(path), "-o", str(tmp_path / "z.csv"), "--static"], capsys)
    assert code == 0
    pr = pd.read_csv(tmp_path / "z_precision.csv")
    assert pr.zone.tolist() == ["H", "H/3"] and np.allclose(pr.point_mm, [report["H"].point_mm, report["H/3"].point_mm],
                                                           rtol=1e-4)
    per_point = pd.read_csv(tmp_path / "z_point_precision.csv")
    assert len(per_point) == static.shape[1]
    assert np.median(per_point.precision_mm) == pytest.approx(np.sqrt(3) * sigma, rel=0.1)
    assert np.median(per_point.precision_mm_averaged) == pytest.approx(np.sqrt(3) * sigma / np.sqrt(5), rel=0.2)


def test_strain_command_radial_and_smooth_options(tmp_path, capsys):
    import pandas as pd

    from pcstrain.io.points_files import write_points_csv
    from test_cli_calibrate import _assert_one_line_error, _run

    pos, _ = _compressed(coarse=True)
    pos[1:] += [0.5, 0.0, 0.0]
    points = tmp_path / "points.csv"
    write_points_csv(PointSeries.from_arrays(pos), points)
    out = tmp_path / "s.csv"
    base = ["strain", "--points", str(points), "--surface", "cylinder", "-o", str(out)]
    for extra, radial_ok in (([], True), (["--axis", "reference"], False), (["--smooth", "3"], True)):
        code, _, _ = _run(base + extra, capsys)
        assert code == 0
        mid = pd.read_csv(out).query("frame == 2")  # a centred average of a linear series keeps its middle
        assert (np.abs(mid.e_radial - 0.3 * 0.004).max() < 1e-3 * 0.3 * 0.004) == radial_ok, extra
    for extra, what in ((["--smooth", "0"], "--smooth"), (["--radial", "sideways"], "--radial")):
        code, _, err = _run(base + extra, capsys)
        _assert_one_line_error(code, err, what)
    code, _, err = _run(["strain", "--points", str(points), "--surface", "plane", "-o", str(out), "--radial", "hoop"],
                        capsys)
    _assert_one_line_error(code, err, "apply to --surface cylinder")


def test_triaxial_command_refuses_bad_input(tmp_path, capsys):
    from test_cli_calibrate import _assert_one_line_error, _run

    pos, _ = _compressed(coarse=True)
    good = _strain_csv(tmp_path, pos)
    text = good.read_text().splitlines()
    cases = {
        "plane.csv": ("frame,id,X,Y,Z,e_xx,e_yy,e_xy\n0,0,1,2,3,0,0,0\n", "missing column e_axial"),
        "empty.csv": ("", "not a CSV file"),
        "text.csv": ("\n".join(text[:5] + [text[5].replace(text[5].split(",")[5], "abc", 1)] + text[6:]), "line 6: e_axial"),
        "dup.csv": ("\n".join(text + [text[1]]), "appears twice"),
        "noref.csv": ("\n".join([text[0]] + [r for r in text[1:] if not r.startswith("0,")]), "no frame 0"),
        "gap.csv": ("\n".join([r for r in text if not r.startswith("2,")]), "frame 2 is missing"),
        "badid.csv": ("\n".join(text + ["1,99999,1,2,3,0,0,0"]), "id 99999 is not in frame 0"),
    }
    for name, (body, what) in cases.items():
        (tmp_path / name).write_text(body)
        code, _, err = _run(["triaxial", "--strain", str(tmp_path / name), "-o", str(tmp_path / "z.csv")], capsys)
        _assert_one_line_error(code, err, what)
    (tmp_path / "q.csv").write_text("frame,q_kpa\n0,0\n1,5\n")
    (tmp_path / "g.csv").write_text("frame,force\n0,0\n")
    for args, what in ((["--stress", str(tmp_path / "q.csv")], "no stress for frame 2"),
                       (["--global", str(tmp_path / "g.csv"), "--height", "150"], "ram_mm"),
                       (["--smooth", "4"], "odd"), (["--measure", "cauchy"], "--measure"),
                       (["--static", "--smooth", "5"], "need at least 7"),
                       (["-o", str(tmp_path / "nowhere" / "z.csv")], "does not exist")):
        out = [] if args[0] == "-o" else ["-o", str(tmp_path / "z.csv")]
        code, _, err = _run(["triaxial", "--strain", str(good), *out, *args], capsys)
        _assert_one_line_error(code, err, what)
    assert not (tmp_path / "z.csv").exists()


def test_a_frame_that_lost_most_points_is_left_out_not_the_material(caplog):
    pos, _ = _compressed()
    valid = np.ones(pos.shape[:2], bool)
    valid[2, 40:] = False  # a blurred frame: almost everything lost
    zones = zone_strains(surface_strain(PointSeries.from_arrays(pos, valid=valid), "cylinder"))
    z = zones["H"]
    assert np.isnan(z.axial[2]) and np.isnan(z.axial_gauge[2]) and z.n_points[2] == 0
    keep = [0, 1, 3, 4]
    assert np.abs(z.axial_gauge - AXIAL)[keep].max() < 1e-12 and z.n_points[0] == pos.shape[1]
    assert "frames 2:" in caplog.text


def test_zone_fit_warns_where_the_zone_is_no_stretched_cylinder(caplog):
    """A shear band (the upper half slides 0.2 mm sideways in the last frame) is not a rigid motion of
    an axisymmetric stretch: the fit's residual says so and a warning names the frame."""
    pos, z = _compressed()
    pos[-1, z > 75.0] += [0.0, 0.2, 0.0]
    zones = zone_strains_of(pos, *np.zeros((3,) + pos.shape[:2]))
    assert np.all(zones["H"].fit_rms_mm[1:-1] < 1e-9) and zones["H"].fit_rms_mm[-1] > 0.01
    assert "frames 4: the zone's axisymmetric fit leaves" in caplog.text
