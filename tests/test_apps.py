import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

pytestmark = pytest.mark.slow  # minutes of rendering: `make test-all` runs it, `make test` (CI) does not

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "apps"))


def test_calibration_check_measures_the_board(tmp_path, stereo_board_views):
    import calibration_check

    from pcstrain.io.calibration import save_rig

    rig, _, left, right = stereo_board_views
    save_rig(rig, tmp_path / "calibration.json")
    for k in range(3):
        cv2.imwrite(str(tmp_path / f"l{k}.png"), left[k])
        cv2.imwrite(str(tmp_path / f"r{k}.png"), right[k])
    rows = calibration_check.check(str(tmp_path / "calibration.json"), str(tmp_path / "l*.png"),
                                   str(tmp_path / "r*.png"), "chessboard:11:8:15")
    assert len(rows) == 3 and all(r["found"] for r in rows)
    # With the true calibration the 15 mm squares measure to within 5 um. Depth noise from
    # ~0.02 px corners is 0.02 * Z^2 / (f * B) = 0.02 * 430^2 / (1400 * 180) mm ~ 15 um, so
    # the board's out-of-plane scatter must stay within twice that.
    assert np.all(np.abs([r["square_error_um"] for r in rows]) < 5)
    assert np.all(np.array([r["flatness_rms_um"] for r in rows]) < 30)


def test_triaxial_report_app(tmp_path):
    import triaxial_report

    rows = triaxial_report.run(tmp_path, (0.0, -0.01), step=28)
    for r in rows:
        if r["applied_axial"]:
            assert abs(r["axial"] - r["applied_axial"]) < 2e-5 and abs(r["axial_gauge"] - r["applied_axial"]) < 2e-5
            assert abs(r["E_sec_MPa"] / r["true_E_sec_MPa"] - 1) < 0.05
    # Barrelling at large strain: the middle third bulges more than the whole height.
    big = {r["zone"]: r["radial"] for r in rows if r["stage"] == 1}
    assert big["H/3"] > big["H"] > 0
    assert (tmp_path / "table1.csv").is_file() and (tmp_path / "report.html").is_file()
    assert cv2.imread(str(tmp_path / "map_e_radial_large_strain.png")).std() > 20


def test_tyre_contact_patch_app(tmp_path):
    import tyre_contact_patch as app

    out = app.run(tmp_path, (0.0, 2.0, 4.0))
    # The paper's wide-angle rig: points 3.5 mm apart along the liner; measured 3 % and 2.5 % low.
    for r in out["rows"][1:]:
        true = app.K_PER_KN * r["load_kN"]
        assert abs(r["centre_strain"] / true - 1) < 0.05 and r["peaks"] >= 2  # centre minimum, edge maxima
    assert out["fit"].r2 > 0.999 and abs(out["fit"].slope * app.K_PER_KN - 1) < 0.05
    assert out["stiffness"] == pytest.approx(1 / app.DEFLECTION_PER_KN, rel=1e-6)
    for name in ("section_e_xx.png", "load_vs_strain.png", "maps/e_xx_02.png"):
        assert cv2.imread(str(tmp_path / name)).std() > 20, name


def test_cad_comparison_app(tmp_path):
    import cad_comparison

    reports = cad_comparison.run(tmp_path, step=24)
    narrow, wide = reports["narrow (10 deg)"], reports["wide (50 deg)"]
    assert wide["rmse_mm"] < narrow["rmse_mm"] < 0.005
    assert all(sum(r["histogram"]["counts"]) == r["n_points"] for r in reports.values())
    assert any("unconstrained" in w for w in wide["warnings"])  # a cylinder leaves its own rotation free
    assert cv2.imread(str(tmp_path / "cad_error_histograms.png")).std() > 20
