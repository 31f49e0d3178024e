import json

import numpy as np
import pytest

from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Cell, Rig
from pcstrain.errors import InputError
from pcstrain.io.calibration import load_rig, rig_to_dict, save_rig


def _rig():
    left = Camera(K=[[1000, 0, 320], [0, 1001, 240], [0, 0, 1]], dist=[-0.1, 0.01, 0, 0, 0], image_size=(640, 480))
    c, s = np.cos(0.3), np.sin(0.3)
    right = Camera(K=[[1010, 0, 322], [0, 1009, 238], [0, 0, 1]], R=[[c, 0, s], [0, 1, 0], [-s, 0, c]],
                   t=[-150, 0, 20], image_size=(640, 480))
    return Rig({"left": left, "right": right}, rms_px=0.08, cell=Cell(r_inner=70, r_outer=80))


def test_round_trip_keeps_everything(tmp_path):
    path = tmp_path / "calibration.json"
    save_rig(_rig(), path)
    back = load_rig(path)
    assert back.names == ["left", "right"]
    for name in back.names:
        a, b = _rig().cameras[name], back.cameras[name]
        assert np.allclose(a.K, b.K) and np.allclose(a.R, b.R) and np.allclose(a.t, b.t)
        assert np.allclose(a.dist, b.dist) and a.image_size == b.image_size
    assert back.cell == Cell(r_inner=70, r_outer=80)
    assert back.rms_px == pytest.approx(0.08)
    data = json.loads(path.read_text())
    assert data["units"] == "mm" and set(data["cameras"]["left"]) == {"K", "dist", "R", "t", "image_size"}


def test_extra_keys_are_ignored(tmp_path):
    d = rig_to_dict(_rig())
    d["vendor_note"] = {"anything": 1}
    d["cameras"]["left"]["serial"] = "X1"
    path = tmp_path / "c.json"
    path.write_text(json.dumps(d))
    assert load_rig(path).names == ["left", "right"]


@pytest.mark.parametrize("mutate, message", [
    (lambda d: d["cameras"]["left"].pop("K"), "missing key cameras.left.K"),
    (lambda d: d["cameras"]["right"].pop("image_size"), "missing key cameras.right.image_size"),
    (lambda d: d.pop("cameras"), "missing key cameras"),
    (lambda d: d["cameras"]["left"].__setitem__("R", [[1, 0, 0], [0, 1, 0]]), "cameras.left.R must have shape"),
    (lambda d: d["cameras"]["left"].__setitem__("R", [[1, 0, 0], [0, 1, 0], [0, 0, -1]]), "proper rotation"),
    (lambda d: d["cameras"]["left"].__setitem__("dist", [0.1, "a"]), "cameras.left.dist"),
    (lambda d: d["cameras"]["left"].__setitem__("t", [0, 0, float("nan")]), "NaN"),
    (lambda d: d["cell"].__setitem__("r_inner", 90.0), "r_inner < r_outer"),
    (lambda d: d["cell"].pop("n_wall"), "missing key cell.n_wall"),
    (lambda d: d.__setitem__("units", "m"), "units"),
])
def test_bad_files_give_one_line_naming_the_key(tmp_path, mutate, message):
    d = rig_to_dict(_rig())
    mutate(d)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))
    with pytest.raises(InputError) as info:
        load_rig(path)
    text = str(info.value)
    assert message in text and "\n" not in text and str(path) in text


def test_not_json_and_missing_file(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text("{ not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_rig(bad)
    with pytest.raises(InputError, match="no such calibration file"):
        load_rig(tmp_path / "absent.json")


def test_failed_write_leaves_no_file(tmp_path, monkeypatch):
    import pcstrain.io.calibration as mod

    def boom(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(mod.json, "dump", boom)
    path = tmp_path / "calibration.json"
    with pytest.raises(InputError, match="No space left"):
        save_rig(_rig(), path)
    assert list(tmp_path.iterdir()) == []
