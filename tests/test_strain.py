"""Point-cloud strain against exact geometry: CST measures, cylinders, noise, lost points."""
import cv2
import numpy as np
import pytest

from pcstrain.analysis.strain import surface_strain
from pcstrain.errors import InputError
from pcstrain.mesh.noise import strain_noise
from pcstrain.mesh.rigid import fit_rigid
from pcstrain.points import PointSeries


def _grid(step=2.0, nx=21, ny=16, z=300.0):
    g = np.mgrid[0:nx, 0:ny].reshape(2, -1).T * step - [step * (nx - 1) / 2, step * (ny - 1) / 2]
    return np.column_stack([g, np.full(len(g), z)])


def _cylinder(r=37.5, h=150.0, dtheta=3.0, dz=3.0):
    th, z = np.meshgrid(np.radians(np.arange(-60, 60.1, dtheta)), np.arange(0, h + 0.01, dz))
    return np.column_stack([r * np.cos(th.ravel()), r * np.sin(th.ravel()), z.ravel()])


ROT = cv2.Rodrigues(np.array([0.1, 0.2, -0.15]))[0]


def _uniform_plane_series():
    """e_xx 0.02, e_yy -0.006, e_xy 0.004 in the local axes, then a rigid rotation and shift."""
    ref = _grid()
    # Local axes of a plane facing the origin: x = world X, y = n x x = -world Y.
    E_local = np.array([[0.02, 0.004], [0.004, -0.006]])
    S = np.diag([1.0, -1.0])
    E = np.zeros((3, 3))
    E[:2, :2] = S @ E_local @ S
    c = ref.mean(axis=0)
    cur = (ref - c) @ (np.eye(3) + E).T @ ROT.T + c + [3.0, 1.0, -2.0]
    return PointSeries.from_arrays(np.stack([ref, cur]))


def test_uniform_strain_under_rotation_to_1e9():
    field = surface_strain(_uniform_plane_series(), "plane", "stretch")
    assert np.nanmax(np.abs(field["e_xx"][1] - 0.02)) < 1e-9
    assert np.nanmax(np.abs(field["e_yy"][1] + 0.006)) < 1e-9
    assert np.nanmax(np.abs(field["e_xy"][1] - 0.004)) < 1e-9
    assert not np.isnan(field["e_xx"][1]).any()
    # Principal strains of the same tensor.
    w = np.linalg.eigvalsh(np.array([[0.02, 0.004], [0.004, -0.006]]))
    assert np.nanmax(np.abs(field["e_1"][1] - w[1])) < 1e-9 and np.nanmax(np.abs(field["e_2"][1] - w[0])) < 1e-9


@pytest.mark.parametrize("measure, fn", [
    ("green", lambda U: 0.5 * (U @ U - np.eye(2))),
    ("log", lambda U: np.diag(np.log(np.linalg.eigvalsh(U))) if np.allclose(U, np.diag(np.diag(U))) else None),
])
def test_other_measures_follow_from_U(measure, fn):
    ref = _grid()
    U = np.diag([1.08, 0.97])
    cur = ref.copy()
    cur[:, 0] = ref[:, 0] * 1.08
    cur[:, 1] = ref[:, 1] * 0.97
    cur = cur @ ROT.T
    field = surface_strain(PointSeries.from_arrays(np.stack([ref, cur])), "plane", measure)
    expected = np.diag(fn(U)) if measure == "green" else np.log([1.08, 0.97])
    assert np.nanmax(np.abs(field["e_xx"][1] - expected[0])) < 1e-9
    assert np.nanmax(np.abs(field["e_yy"][1] - expected[1])) < 1e-9


def test_small_strain_is_the_linear_cst_and_needs_rigid_removal():
    series = _uniform_plane_series()
    with_removal = surface_strain(series, "plane", "small", remove_rigid=True)
    # Linear strain of F = R(I + E): after removing R, exactly E up to O(E^2) from the fit.
    assert np.nanmax(np.abs(with_removal["e_xx"][1] - 0.02)) < 2e-4
    assert with_removal.rigid[1].angle_deg == pytest.approx(np.degrees(np.linalg.norm([0.1, 0.2, -0.15])), abs=0.05)


def test_pure_rigid_motion_gives_no_strain():
    for ref in (_grid(), _cylinder()):
        cur = ref @ ROT.T + [5.0, -3.0, 12.0]
        series = PointSeries.from_arrays(np.stack([ref, cur]))
        for surface in ("plane", "cylinder"):
            if surface == "cylinder" and ref.shape[0] == _grid().shape[0]:
                continue
            field = surface_strain(series, surface, "stretch")
            for name in field.names:
                assert np.nanmax(np.abs(field[name][1])) < 1e-12, name


def test_cylinder_axial_and_radial_to_1e6():
    ref = _cylinder()
    cur = ref * [1.005, 1.005, 0.99]
    cur_moved = cur @ ROT.T + [1.0, 2.0, 3.0]
    field = surface_strain(PointSeries.from_arrays(np.stack([ref, cur, cur_moved])), "cylinder", "stretch")
    for f in (1, 2):
        assert np.nanmax(np.abs(field["e_axial"][f] + 0.01)) < 1e-6
        assert np.nanmax(np.abs(field["e_circ"][f] - 0.005)) < 1e-6
        assert np.nanmax(np.abs(field["e_radial"][f] - 0.005)) < 1e-6
    # With the reference axis, a rigid motion of the specimen shows up as radial "strain".
    fixed_axis = surface_strain(PointSeries.from_arrays(np.stack([ref, cur_moved])), "cylinder", axis="reference",
                                radial="axis")
    assert np.nanmax(np.abs(fixed_axis["e_radial"][1])) > 0.01
    # Each frame's own axis gives the same radial strain as the hoop estimator on an exact cylinder.
    about_frame = surface_strain(PointSeries.from_arrays(np.stack([ref, cur_moved])), "cylinder", radial="axis")
    assert np.nanmax(np.abs(about_frame["e_radial"][1] - 0.005)) < 1e-6


def test_strain_noise_matches_cst_error_propagation():
    """0.002 mm position noise on a 2 mm grid: measured strain noise within 5 % of the prediction (2.3 % seen)."""
    ref = _grid(nx=31, ny=21)
    rng = np.random.default_rng(1)
    sigma = 0.002
    pos = ref[None] + rng.normal(0, sigma, (41, len(ref), 3))
    series = PointSeries.from_arrays(pos)
    for spacing in (None, 2):
        field = surface_strain(series, "plane", spacing=spacing)
        pred = strain_noise(field.mesh, field.frames0, sigma * np.sqrt(2), field.weights)
        for k, name in enumerate(("e_xx", "e_yy", "e_xy")):
            measured = np.sqrt(np.nanmean(field[name][1:] ** 2))
            predicted = np.sqrt(np.nanmean(pred[:, k] ** 2))
            assert measured == pytest.approx(predicted, rel=0.05), (spacing, name, measured, predicted)
            assert 1e-4 < measured < 2e-3


def test_lost_points_never_get_strain_and_the_rest_keeps_it():
    series = _uniform_plane_series()
    rng = np.random.default_rng(2)
    lost = rng.choice(series.n_points, int(0.05 * series.n_points), replace=False)
    valid = series.valid.copy()
    valid[1, lost] = False
    field = surface_strain(PointSeries.from_arrays(series.positions, valid=valid), "plane")
    assert np.all(np.isnan(field["e_xx"][1, lost]))
    # Strain exactly where a point keeps at least one triangle with no lost corner.
    tri = field.mesh.triangles
    intact = ~np.isin(tri, lost).any(axis=1)
    has_intact = np.zeros(series.n_points, bool)
    has_intact[tri[intact].ravel()] = True
    assert np.array_equal(np.isfinite(field["e_xx"][1]), has_intact)
    assert has_intact.sum() > 0.93 * series.n_points
    assert np.nanmax(np.abs(field["e_xx"][1] - 0.02)) < 1e-9


def test_star_mesh_spacing_gives_same_uniform_strain():
    field = surface_strain(_uniform_plane_series(), "plane", spacing=3)
    assert field.mesh.owner is not None
    vals = field["e_xx"][1]
    assert np.isfinite(vals).sum() > 0.5 * len(vals)
    assert np.nanmax(np.abs(vals - 0.02)) < 1e-9


def test_area_weighting_option():
    field = surface_strain(_uniform_plane_series(), "plane", weighting="area")
    assert np.nanmax(np.abs(field["e_yy"][1] + 0.006)) < 1e-9


def test_rigid_fit_recovers_motion():
    ref = _cylinder()
    motion = fit_rigid(ref, ref @ ROT.T + [1.0, -2.0, 0.5])
    assert np.allclose(motion.R, ROT, atol=1e-12) and np.allclose(motion.t, [1.0, -2.0, 0.5], atol=1e-10)
    assert np.allclose(motion.remove(ref @ ROT.T + [1.0, -2.0, 0.5]), ref, atol=1e-10)


def test_bad_geometry_is_refused():
    line = np.column_stack([np.arange(20.0), np.zeros(20), np.zeros(20)])
    with pytest.raises(InputError, match="collinear"):
        surface_strain(PointSeries.from_arrays(np.stack([line, line])), "plane")
    few = _grid()[:2]
    with pytest.raises(InputError, match="frame 0: 2 valid points"):
        surface_strain(PointSeries.from_arrays(np.stack([few, few])), "plane")
    ref = _grid()
    valid = np.ones((2, len(ref)), bool)
    valid[1, 2:] = False
    with pytest.raises(InputError, match="frame 1: 2 valid points"):
        surface_strain(PointSeries.from_arrays(np.stack([ref, ref]), valid=valid), "plane")
    with pytest.raises(InputError, match="`measure`"):
        surface_strain(PointSeries.from_arrays(np.stack([ref, ref])), "plane", "engineering")


@pytest.mark.parametrize("options", [dict(surface="cylinder", measure="small", radial="axis"),
                                     dict(surface="plane", measure="green", weighting="area")])
def test_chunks_of_frames_join_to_the_same_numbers(options):
    # What the cluster runs (tests/test_cluster.py): frames from frame 0's plan alone, in any split.
    from pcstrain.analysis.strain import StrainPlan

    rng = np.random.default_rng(0)
    ref = _cylinder() if options["surface"] == "cylinder" else _grid()
    pos = np.stack([ref * [1 + 1e-3 * k, 1 + 1e-3 * k, 1 - 2e-3 * k] + rng.normal(0, 2e-3, ref.shape)
                    for k in range(5)])
    valid = rng.random(pos.shape[:2]) > 0.05
    valid[0] = True
    series = PointSeries.from_arrays(pos, valid=valid)
    whole = surface_strain(series, **options)
    plan = StrainPlan.prepare(series, **options)
    parts = [plan.frames(series.positions[a:a + 2], series.valid[a:a + 2], a) for a in (2, 0, 4)]  # any order
    parts = [parts[1], parts[0], parts[2]]
    joined = plan.field(series, np.concatenate([p[0] for p in parts]), [m for p in parts for m in p[1]],
                        [c for p in parts for c in p[2]])
    assert np.array_equal(joined.values, whole.values, equal_nan=True)
    assert np.isfinite(whole.values[1:]).mean() > 0.5
    assert [c.radius for c in joined.cylinders] == [c.radius for c in whole.cylinders]
