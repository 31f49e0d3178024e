import sys
from pathlib import Path

import cv2
import numpy as np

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
