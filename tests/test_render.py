"""Off-screen figures: real pictures with a colour bar, and ParaView files with every field."""
import cv2
import numpy as np
import pytest

from pcstrain.io.vtk import write_strain_vtk
from pcstrain.render.maps import rendering_available, strain_map, strain_map_series


def _plane():
    g = np.mgrid[0:20, 0:15].reshape(2, -1).T.astype(float) * 2.0
    pts = np.column_stack([g, np.full(len(g), 300.0)])
    from scipy.spatial import Delaunay

    return pts, Delaunay(g).simplices


def test_strain_map_png(tmp_path):
    if not rendering_available():
        pytest.skip("no off-screen OpenGL on this machine")
    pts, tri = _plane()
    values = pts[:, 0] / 40.0 * 0.01
    values[5] = np.nan  # a lost point: drawn grey, not coloured
    out = tmp_path / "map.png"
    strain_map(pts, tri, values, out, "e_xx", limits=(0.0, 0.01), size=(640, 480), title="test")
    img = cv2.imread(str(out))
    assert img.shape == (480, 640, 3) and img.std() > 20
    bar = img[:, int(0.85 * img.shape[1]):]
    assert len(np.unique(bar.reshape(-1, 3), axis=0)) > 30  # the colour bar is there


def test_strain_vtk_series(tmp_path):
    import pyvista as pv

    pts, tri = _plane()
    P = np.stack([pts, pts * [1.01, 1, 1]])
    P[1, 3] = np.nan
    e = np.stack([np.zeros(len(pts)), np.full(len(pts), 0.01)])
    pvd = write_strain_vtk(P, tri, {"e_xx": e, "e_yy": -e}, tmp_path)
    assert "frame_00001.vtp" in pvd.read_text()
    mesh = pv.read(tmp_path / "strain_frames" / "frame_00001.vtp")
    assert set(mesh.point_data.keys()) >= {"e_xx", "e_yy"}
    assert mesh.n_cells < len(tri)  # triangles touching the lost point are not drawn


def test_strain_map_series_shares_one_scale(tmp_path):
    if not rendering_available():
        pytest.skip("no off-screen OpenGL on this machine")
    pts, tri = _plane()
    P = np.stack([pts, pts, pts])
    e = np.stack([np.zeros(len(pts)), pts[:, 0] / 40 * 0.01, pts[:, 0] / 40 * 0.02])
    paths = strain_map_series(P, tri, e, tmp_path, "e_xx", view="inside", size=(640, 480))
    assert [p.name for p in paths] == ["e_xx_00001.png", "e_xx_00002.png"]
    a, b = (cv2.imread(str(p)) for p in paths)
    assert a.std() > 20 and b.std() > 20 and not np.array_equal(a, b)
    # One colour scale: the scalar bar, at the right, is the same picture in both frames.
    w = a.shape[1]
    assert np.array_equal(a[60:-60, int(0.81 * w):], b[60:-60, int(0.81 * w):])
