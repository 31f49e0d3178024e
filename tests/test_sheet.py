import json

import numpy as np
import pytest

from pcstrain.camera.rig import Rig

from pcstrain.camera.sheet import (calibrate_sheet_image, detect_sheet, load_sheet, projected_dot_bias,
                                   sheet_from_dict)
from pcstrain.errors import InputError
from pcstrain.synth.rigs import CELL_SHEET, sheet_images


def test_sheet_calibration_recovers_each_camera(cell_sheet_images):
    rig, spec, images = cell_sheet_images
    for name, img in images.items():
        fit, det = calibrate_sheet_image(spec, img.astype(float), name)
        est, true = fit.camera, rig.cameras[name]
        assert det.n > 500
        assert fit.rms_px < 0.05
        assert abs(est.K[0, 0] / true.K[0, 0] - 1) < 0.0005
        assert np.linalg.norm(est.K[:2, 2] - true.K[:2, 2]) < 0.5
        assert np.linalg.norm(est.center - true.center) < 0.1


def test_labels_are_absolute_and_centroids_subpixel(cell_sheet_images):
    rig, spec, images = cell_sheet_images
    cam = rig.cameras["left"]
    det = detect_sheet(spec, images["left"].astype(float))
    true = cam.project(spec.position(det.ab[:, 0], det.ab[:, 1]))
    err = det.uv - true
    # A wrong label would be a whole pitch (~30 px) off.
    assert np.abs(err).max() < 0.2
    # Correcting the perspective bias of the discs brings the centroids closer to the truth.
    bias = projected_dot_bias(cam, spec, det.ab, det.diameters)
    assert np.sqrt(np.mean(np.sum((err - bias) ** 2, 1))) < np.sqrt(np.mean(np.sum(err ** 2, 1)))


def test_symmetric_marker_layout_is_refused(cell_sheet_images):
    rig, _, _ = cell_sheet_images
    d = dict(CELL_SHEET, markers=[{"col": c, "row": r, "diameter_mm": 3.0} for c, r in ((20, 12), (24, 12), (20, 16), (24, 16))])
    spec = sheet_from_dict(d)
    img = sheet_images(Rig({"left": rig.cameras["left"]}), spec, supersample=2)["left"]  # one view is enough
    with pytest.raises(InputError, match="orientation"):
        detect_sheet(spec, img.astype(float), "left.png")


def test_charuco_sheet(cell_sheet_images):
    rig, _, _ = cell_sheet_images
    spec = sheet_from_dict({"kind": "charuco", "radius_mm": 80.1, "theta0_deg": -30.0, "z0_mm": 20.0,
                            "square_mm": 10.0, "marker_mm": 7.0, "squares_x": 16, "squares_y": 12})
    cam = rig.cameras["left"]
    img = sheet_images(rig, spec, supersample=3)["left"]
    fit, det = calibrate_sheet_image(spec, img.astype(float), "left")
    assert det.n > 60
    assert fit.rms_px < 0.1
    assert abs(fit.camera.K[0, 0] / cam.K[0, 0] - 1) < 0.002
    assert np.linalg.norm(fit.camera.center - cam.center) < 0.5


@pytest.mark.parametrize("change, message", [
    (lambda d: d.pop("radius_mm"), "missing key radius_mm"),
    (lambda d: d.__setitem__("pitch_s_mm", "five"), "pitch_s_mm must be a number"),
    (lambda d: d.__setitem__("cols", -3), "cols must be a positive number"),
    (lambda d: d.__setitem__("markers", [{"col": 1}]), "markers[0]"),
    (lambda d: d.__setitem__("markers", []), "at least 2 markers"),
    (lambda d: d.__setitem__("kind", "stars"), "kind must be"),
])
def test_bad_sheet_json(tmp_path, change, message):
    d = json.loads(json.dumps(CELL_SHEET))
    change(d)
    path = tmp_path / "sheet.json"
    path.write_text(json.dumps(d))
    with pytest.raises(InputError) as info:
        load_sheet(path)
    assert message in str(info.value) and str(path) in str(info.value)


def test_blank_image_is_a_clear_error():
    spec = sheet_from_dict(CELL_SHEET)
    with pytest.raises(InputError, match="blank.png: found 0 dots"):
        detect_sheet(spec, np.full((200, 300), 180.0), "blank.png")


def test_dots_left_unlabelled_are_counted(cell_sheet_images):
    """Every dot found is labelled or counted as left out; stray dots between the lattice's (half a pitch
    off it on both axes) are left out with the neighbours they make incoherent."""
    import cv2

    from pcstrain.imaging.blobs import detect_dots

    _, spec, images = cell_sheet_images
    img = images["left"].astype(float)
    det = detect_sheet(spec, img)
    assert det.dropped == len(detect_dots(img).areas) - det.n
    at = {tuple(np.round(ab / [spec.pitch_s_mm, spec.pitch_z_mm]).astype(int)): uv for ab, uv in zip(det.ab, det.uv)}
    cells = sorted(at)
    painted = []
    for i, j in (cells[len(cells) // 3], cells[len(cells) // 2], cells[2 * len(cells) // 3]):
        x, y = (at[(i, j)] + at[(i + 1, j + 1)]) / 2
        painted.append((x, y))
        cv2.circle(img, (int(round(x)), int(round(y))), 5, float(np.percentile(img, 1)), -1)
    strays = detect_sheet(spec, img)
    assert strays.dropped == len(detect_dots(img).areas) - strays.n
    assert strays.dropped >= det.dropped + 3 * 5  # each stray and the dots about it
    # The strays themselves are among the dots left out: no labelled dot lies where one was painted.
    gaps = np.linalg.norm(strays.uv[:, None] - np.array(painted)[None], axis=2).min(axis=0)
    assert (gaps > 3.0).all(), gaps
