"""A 360-degree rig through the cell: front and rear stereo pairs reconstructed each on its own and
merged into one points.csv, on exactly ray-traced images (noise 1 grey level).

The rig is the triaxial pair (cameras 25 and 85 degrees round the axis) and its copy turned 180
degrees about the cell axis, each camera cut to a window about the arc its pair shares. Frame 1
compresses the specimen 0.1 % axially with radial strain +0.03 % and shifts it 0.5 mm rigidly
towards the front pair. The pairs' views do not overlap (each sees about 90 degrees of arc), so
each half is held against the analytic surface.

Measured (272 x 144 windows, step 10, 210 points per pair valid in both frames): distance of
frame 0's points from the true surface <= 1.1 um, frame 1's displacement error <= 0.8 um (both
pairs); zone-mean hoop (radial) strain of the merged cloud off by 2.9e-6 (3e-6 per side).
"""
import json
import shutil

import cv2
import numpy as np
import pandas as pd
import pytest

from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Cell, Rig
from pcstrain.io.calibration import save_rig
from pcstrain.synth.rigs import triaxial_rig
from pcstrain.synth.scenes import CylinderSpecimen, render_specimen, specimen_speckle

from pcstrain.cli import main

from test_cli_calibrate import _run

CELL = Cell(r_inner=70.0, r_outer=80.0, n_wall=1.49, n_inside=1.33)
AXIAL, RADIAL = -0.001, 0.0003
TOWARDS_FRONT = 0.5 * np.array([np.cos(np.radians(55.0)), np.sin(np.radians(55.0)), 0.0])
SIZE = (272, 144)


def _window(cam: Camera, aim: np.ndarray) -> Camera:
    """``cam`` cut to a SIZE window centred where it sees ``aim`` (the principal point moved)."""
    u, v = cam.project(aim[None])[0]
    K = cam.K.copy()
    K[0, 2] -= round(u) - SIZE[0] // 2
    K[1, 2] -= round(v) - SIZE[1] // 2
    return Camera(K=K, dist=cam.dist, R=cam.R, t=cam.t, image_size=SIZE)


def four_camera_rig() -> Rig:
    """Front pair (left, right) and its copy turned 180 degrees about the axis (rear_left, rear_right)."""
    base = triaxial_rig()
    aim = np.array([37.5 * np.cos(np.radians(55.0)), 37.5 * np.sin(np.radians(55.0)), 80.0])
    turn = np.diag([-1.0, -1.0, 1.0])  # 180 degrees about Z, the cell axis
    cams = {}
    for name, cam in base.cameras.items():
        cams[name] = _window(cam, aim)
    for name, cam in base.cameras.items():
        rear = Camera(K=cam.K, dist=cam.dist, R=cam.R @ turn.T, t=cam.t, image_size=cam.image_size)
        cams["rear_" + name] = _window(rear, turn @ aim)
    return Rig(cams, cell=CELL)


def _main(argv: list[str]) -> int:
    try:
        main(argv)
    except SystemExit as exc:
        return exc.code
    return 0


@pytest.fixture(scope="module")
def run360(tmp_path_factory):
    """The rendered frames and their merged reconstruction (step 10)."""
    folder = tmp_path_factory.mktemp("pairs360")
    rig = four_camera_rig()
    specimen = CylinderSpecimen()
    speckle = specimen_speckle(specimen, 0.4, seed=3)
    rng = np.random.default_rng(0)
    states = [specimen, specimen.deformed(axial=AXIAL, radial=RADIAL, shift=TOWARDS_FRONT)]
    for k, state in enumerate(states):
        for name, cam in rig.cameras.items():
            cv2.imwrite(str(folder / f"{name}_{k}.png"), render_specimen(cam, state, speckle, CELL, rng=rng))
    save_rig(rig, folder / "calibration.json")
    out = folder / "run"
    code = _main(["reconstruct", "--calibration", str(folder / "calibration.json"),
                  *[a for n in rig.names for a in ("--image", f"{n}={folder}/{n}_*.png")],
                  "--pairs", "left:right,rear_left:rear_right", "-o", str(out), "--step", "10"])
    assert code == 0
    return out, states


def test_front_and_rear_pairs_merge_into_one_cloud_on_the_truth(run360):
    out, (ref, moved) = run360
    df = pd.read_csv(out / "points.csv")
    assert list(df.columns) == ["frame", "id", "X", "Y", "Z", "zncc", "valid", "pair"]
    f0, f1 = df[df.frame == 0].set_index("id"), df[df.frame == 1].set_index("id")
    assert f0.index.is_unique and set(f0.pair) == {0, 1}
    assert json.loads((out / "settings.json").read_text())["pairs"] == [["left", "right"], ["rear_left", "rear_right"]]
    for p, side in ((0, 55.0), (1, 235.0)):
        ok = (f0.pair == p) & (f0.valid == 1) & (f1.valid == 1)
        assert ok.sum() >= 200, p
        P0, P1 = f0.loc[ok, list("XYZ")].to_numpy(), f1.loc[ok, list("XYZ")].to_numpy()
        theta = np.degrees(np.arctan2(P0[:, 1], P0[:, 0]))
        assert np.abs(np.angle(np.exp(1j * np.radians(theta - side)))).max() < np.radians(60.0), p  # its own side
        # Frame 0 on the reference surface; frame 1 where the material point of frame 0 moved.
        gap0 = np.abs(np.hypot(P0[:, 0], P0[:, 1]) - ref.radius)
        a, Z = ref.radius * np.arctan2(P0[:, 1], P0[:, 0]), P0[:, 2]
        miss1 = np.linalg.norm(P1 - P0 - (moved.position(a, Z) - ref.position(a, Z)), axis=1)
        assert gap0.max() <= 0.002 and miss1.max() <= 0.002, p


def test_merged_cloud_hoop_strain_unbiased_by_a_rigid_shift(run360, tmp_path, capsys):
    out, _ = run360
    code, _, err = _run(["strain", "--points", str(out / "points.csv"), "--surface", "cylinder",
                         "-o", str(tmp_path / "strain.csv")], capsys)
    assert code == 0, err
    s = pd.read_csv(tmp_path / "strain.csv")
    pair = pd.read_csv(out / "points.csv").query("frame == 0").set_index("id").pair
    s1 = s[s.frame == 1].dropna(subset=["e_radial"])
    assert abs(s1.e_radial.mean() - RADIAL) <= 1e-5
    assert np.abs(s1.groupby(s1.id.map(pair)).e_radial.mean() - RADIAL).max() <= 1e-5  # each side as well



def test_change_of_diameter_where_both_sides_are_seen(run360, tmp_path, capsys):
    """Both sides in one cloud: the axis fitted in each frame is the specimen's own (the 0.5 mm shift
    moves it, an expansion does not), so the change of distance to it (``--radial axis``) is the
    change of diameter, right on each side; frame 0's axis reads the shift as +-1.3 % on the two
    sides. The zone fit of ``triaxial`` (rigid motion + axisymmetric stretch) sees the same."""
    out, _ = run360
    pair = pd.read_csv(out / "points.csv").query("frame == 0").set_index("id").pair
    side_error = {}
    for axis in ("frame", "reference"):
        strain = tmp_path / f"strain_{axis}.csv"
        code, _, err = _run(["strain", "--points", str(out / "points.csv"), "--surface", "cylinder", "--radial", "axis",
                             "--axis", axis, "-o", str(strain)], capsys)
        assert code == 0, err
        s1 = pd.read_csv(strain).query("frame == 1").dropna(subset=["e_radial"])
        side_error[axis] = (s1.groupby(s1.id.map(pair)).e_radial.mean() - RADIAL).abs()
    assert side_error["frame"].max() <= 1e-5
    assert side_error["reference"].min() > 1e-2  # what a single pair about a fixed axis would report
    code, _, err = _run(["triaxial", "--strain", str(tmp_path / "strain_frame.csv"), "-o", str(tmp_path / "zones.csv")],
                        capsys)
    assert code == 0, err
    H = pd.read_csv(tmp_path / "zones.csv").query("frame == 1 and zone == 'H'").iloc[0]
    assert abs(H.e_radial - RADIAL) <= 1e-5 and abs(H.e_radial_fit - RADIAL) <= 1e-5
    assert abs(H.e_axial_fit - AXIAL) <= 1e-5

def test_reordered_pairs_redo_what_changed_and_merge_the_same_points(run360, tmp_path, caplog):
    out, _ = run360
    rerun = tmp_path / "run"
    shutil.copytree(out, rerun)
    folder = out.parent
    code = _main(["reconstruct", "--calibration", str(folder / "calibration.json"),
                  *[a for n in ("left", "right", "rear_left", "rear_right") for a in ("--image", f"{n}={folder}/{n}_*.png")],
                  "--pairs", "rear_left:rear_right,left:right", "-o", str(rerun), "--step", "10"])
    assert code == 0
    # Each pair folder now holds the other pair: its saved frame is redone, never mixed in.
    assert "pair_0: redoing saved frame 1: calibration" in caplog.text and "pair_1: redoing saved frame 1" in caplog.text
    old, new = pd.read_csv(out / "points.csv"), pd.read_csv(rerun / "points.csv")
    cols = ["frame", "X", "Y", "Z", "zncc", "valid"]
    for p in (0, 1):
        a = old[old.pair == p][cols].reset_index(drop=True)
        b = new[new.pair == 1 - p][cols].reset_index(drop=True)
        pd.testing.assert_frame_equal(a, b)
    assert json.loads((rerun / "settings.json").read_text())["fingerprint"] != \
        json.loads((out / "settings.json").read_text())["fingerprint"]


@pytest.mark.parametrize("args, says", [
    (["--pairs", "left:nope"], "nope"),
    (["--pairs", "left:left"], "itself"),
    (["--pairs", "left:right,right:left"], "twice"),
    (["--pairs", "left-right"], "left-right"),
    (["--pairs", "left:right", "--left", "x.png"], "--left"),
    ([], "--left and --right"),
])
def test_bad_pairs_refused_in_one_line(tmp_path, capsys, args, says):
    save_rig(four_camera_rig(), tmp_path / "calibration.json")
    code, _, err = _run(["reconstruct", "--calibration", str(tmp_path / "calibration.json"), "-o", str(tmp_path / "out"),
                         "--image", f"left={tmp_path}/*.png", *args], capsys)
    assert code != 0 and says in err and len(err.strip().splitlines()) <= 3 and "Traceback" not in err
    assert not (tmp_path / "out" / "points.csv").exists()


def test_unrolled_map_of_the_merged_cloud_keeps_each_side_whole(run360, tmp_path):
    """The full circumference unrolled with the seam in a gap between the sides (never through one), and
    drawn: both sides on one map, each spanning what it saw."""
    from pcstrain.mesh.surfaces import fit_cylinder, unroll
    from pcstrain.render.plots import unrolled_map

    out, _ = run360
    f0 = pd.read_csv(out / "points.csv").query("frame == 0 and valid == 1")
    P = f0[list("XYZ")].to_numpy()
    arc = unroll(P, fit_cylinder(P))[:, 0]
    for p in (0, 1):
        side = arc[f0.pair.to_numpy() == p]
        assert np.ptp(side) < 0.5 * np.pi * 37.5, p  # each side about 90 degrees of arc, not cut in two
    assert np.ptp(arc) > np.pi * 37.5  # the map spans more than half the circumference
    unrolled_map(arc, P[:, 2], f0.zncc.to_numpy(), tmp_path / "map.png", "zncc")
    assert cv2.imread(str(tmp_path / "map.png")).std() > 20
