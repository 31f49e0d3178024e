"""Check a stereo calibration the way a lab does: measure a known board with it.

Given calibration.json and stereo images of a board, every view's board corners are
triangulated and the square size measured in 3-D; a good calibration measures it
to a few micrometres and puts the corners on a plane. Built on the public API only.

    python apps/calibration_check.py calibration.json "left_*.png" "right_*.png" chessboard:11:8:15
"""
from __future__ import annotations

import sys

import numpy as np

import pcstrain
from pcstrain.io import expand_glob, read_grey_u8


def check(calibration: str, left_glob: str, right_glob: str, board: str) -> list[dict]:
    rig = pcstrain.load_rig(calibration)
    spec = pcstrain.parse_board(board)
    left, right = rig.cameras[rig.names[0]], rig.cameras[rig.names[1]]
    rows = []
    for lf, rf in zip(expand_glob(left_glob), expand_glob(right_glob)):
        a, b = pcstrain.detect(spec, read_grey_u8(lf)), pcstrain.detect(spec, read_grey_u8(rf))
        if a is None or b is None:
            rows.append({"view": lf.name, "found": False})
            continue
        X, reproj = pcstrain.triangulate(pcstrain.Rig({"left": left, "right": right}), [a.image_points, b.image_points])
        grid = X.reshape(spec.rows, spec.cols, 3)
        steps = np.concatenate([np.linalg.norm(np.diff(grid, axis=0), axis=2).ravel(),
                                np.linalg.norm(np.diff(grid, axis=1), axis=2).ravel()])
        centred = X - X.mean(axis=0)
        flatness = np.linalg.svd(centred, compute_uv=False)[2] / np.sqrt(len(X))
        rows.append({"view": lf.name, "found": True, "square_mm": float(steps.mean()),
                     "square_error_um": 1000 * float(steps.mean() - spec.pitch),
                     "flatness_rms_um": 1000 * float(flatness), "reprojection_px": float(np.sqrt(np.mean(reproj ** 2)))})
    return rows


def main(argv: list[str]) -> int:
    if len(argv) != 4:
        print(__doc__.strip().splitlines()[-1].strip())
        return 2
    for row in check(*argv):
        if not row["found"]:
            print(f"{row['view']}: board not found")
            continue
        print(f"{row['view']}: square {row['square_mm']:.4f} mm ({row['square_error_um']:+.1f} um), "
              f"flatness {row['flatness_rms_um']:.1f} um RMS, reprojection {row['reprojection_px']:.3f} px")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
