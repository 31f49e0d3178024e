"""The demo: the most complete job pcstrain runs today, on data it renders itself.

It renders a stereo pair's chessboard views and a triaxial cell's wrapped target
sheet from known cameras (``pcstrain.synth.rigs``), writes the images, calibrates
from the image files exactly as a user would, and reports each estimate against
the truth that rendered it.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from pcstrain.camera.boards import calibrate_stereo, parse_board
from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Cell, Rig
from pcstrain.camera.sheet import calibrate_sheet_image, sheet_from_dict
from pcstrain.errors import InputError
from pcstrain.io.atomic import atomic_open
from pcstrain.io.calibration import save_rig
from pcstrain.io.images import expand_glob, read_grey, read_grey_u8
from pcstrain.synth.rigs import CELL_SHEET, board_views, sheet_images, stereo_board_rig, triaxial_rig

BOARD = "chessboard:11:8:15"
N_VIEWS = 12


def _compare(name: str, est: Camera, true: Camera) -> dict:
    return {
        "camera": name,
        "fx_error_pct": 100 * (est.K[0, 0] / true.K[0, 0] - 1),
        "fy_error_pct": 100 * (est.K[1, 1] / true.K[1, 1] - 1),
        "principal_point_error_px": float(np.linalg.norm(est.K[:2, 2] - true.K[:2, 2])),
        "centre_error_mm": float(np.linalg.norm(est.center - true.center)),
    }


def _write_images(folder: Path, prefix: str, images: list[np.ndarray]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for k, img in enumerate(images):
        if not cv2.imwrite(str(folder / f"{prefix}_{k:02d}.png"), img):
            raise InputError(f"{folder}: cannot write images here")


def run_demo(outdir: Path, say: Callable[[str], None] = print) -> dict:
    """Render, calibrate and report; returns the report written to ``outdir/report.json``."""
    outdir = Path(outdir)
    try:
        outdir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{outdir}: cannot create the output folder ({exc.strerror})") from None
    report: dict = {}

    say(f"rendering {N_VIEWS} stereo chessboard views from a known rig ...")
    truth = stereo_board_rig()
    spec = parse_board(BOARD)
    left, right = board_views(truth, spec, N_VIEWS)
    _write_images(outdir / "stereo_board", "left", left)
    _write_images(outdir / "stereo_board", "right", right)
    lf = expand_glob(str(outdir / "stereo_board" / "left_*.png"))
    rf = expand_glob(str(outdir / "stereo_board" / "right_*.png"))
    rig, cal = calibrate_stereo(spec, [read_grey_u8(f) for f in lf], [read_grey_u8(f) for f in rf],
                                [f.name for f in lf])
    save_rig(rig, outdir / "stereo_calibration.json")
    report["stereo"] = {
        "rms_px": cal.rms_px, "views": len(cal.view_names), "rejected": cal.rejected,
        "baseline_error_pct": 100 * (rig.baseline() / truth.baseline() - 1),
        "cameras": [_compare(n, rig.cameras[n], truth.cameras[n]) for n in truth.names],
    }
    say(f"  stereo RMS {cal.rms_px:.4f} px; baseline {rig.baseline():.3f} mm "
        f"(true {truth.baseline():.3f}, error {report['stereo']['baseline_error_pct']:+.4f} %)")
    for c in report["stereo"]["cameras"]:
        say(f"  {c['camera']}: fx error {c['fx_error_pct']:+.4f} %, principal point off by {c['principal_point_error_px']:.3f} px")

    say("rendering the triaxial cell's wrapped target sheet into two cameras ...")
    cell_truth = triaxial_rig()
    sheet = sheet_from_dict(CELL_SHEET)
    images = sheet_images(cell_truth, sheet)
    (outdir / "cell_sheet").mkdir(exist_ok=True)
    with atomic_open(outdir / "cell_sheet" / "sheet.json") as fh:
        json.dump(CELL_SHEET, fh, indent=2)
    cams, rows = {}, []
    for name, img in images.items():
        path = outdir / "cell_sheet" / f"{name}.png"
        cv2.imwrite(str(path), img)
        fit, det = calibrate_sheet_image(sheet, read_grey(path), name=str(path))
        cams[name] = fit.camera
        row = _compare(name, fit.camera, cell_truth.cameras[name]) | {"targets": det.n, "rms_px": fit.rms_px}
        rows.append(row)
        say(f"  {name}: {det.n} targets, RMS {fit.rms_px:.4f} px, fx error {row['fx_error_pct']:+.4f} %, "
            f"camera centre off by {row['centre_error_mm']:.4f} mm")
    save_rig(Rig(cams, rms_px=max(r["rms_px"] for r in rows), cell=Cell(r_inner=70.0, r_outer=80.0)),
             outdir / "cell_calibration.json")
    report["sheet"] = rows

    with atomic_open(outdir / "report.json") as fh:
        json.dump(report, fh, indent=2)
    say(f"wrote {outdir / 'stereo_calibration.json'}, {outdir / 'cell_calibration.json'} and {outdir / 'report.json'}")
    return report
