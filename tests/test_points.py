import numpy as np
import pytest

from pcstrain.errors import InputError
from pcstrain.points import PointSeries
from pcstrain.io.points_files import read_points_csv, read_series, write_points_csv, write_series_h5


def _series():
    rng = np.random.default_rng(0)
    pos = rng.uniform(-10, 10, (3, 50, 3))
    valid = np.ones((3, 50), bool)
    valid[2, [3, 7]] = False
    return PointSeries.from_arrays(pos, ids=np.arange(100, 150), valid=valid, quality=rng.uniform(0.9, 1, (3, 50)))


@pytest.mark.parametrize("name", ["points.csv", "series.h5"])
def test_round_trip(tmp_path, name):
    s = _series()
    path = tmp_path / name
    (write_points_csv if name.endswith(".csv") else write_series_h5)(s, path)
    back = read_series(path)
    assert np.array_equal(back.ids, s.ids) and np.array_equal(back.valid, s.valid)
    assert np.allclose(back.positions[s.valid], s.positions[s.valid], atol=1e-6)
    assert np.all(np.isnan(back.positions[~s.valid]))
    assert np.allclose(back.quality[s.valid], s.quality[s.valid], atol=1e-5)


def test_invalid_rows_have_no_numbers(tmp_path):
    path = tmp_path / "points.csv"
    write_points_csv(_series(), path)
    row = [line for line in path.read_text().splitlines() if line.startswith("2,103,")][0]
    assert row == "2,103,,,,,0"


def test_absent_rows_are_lost_points(tmp_path):
    path = tmp_path / "p.csv"
    path.write_text("frame,id,X,Y,Z\n0,1,0,0,0\n0,2,1,0,0\n0,3,0,1,0\n1,1,0,0,0.1\n1,3,0,1,0.1\n")
    s = read_points_csv(path)
    assert s.valid.tolist() == [[True, True, True], [True, False, True]]


@pytest.mark.parametrize("text, message", [
    ("frame,id,X,Y\n0,1,0,0\n", "missing column Z"),
    ("frame,id,X,Y,Z\n", "no data rows"),
    ("frame,id,X,Y,Z\n0,1,0,0,0\n1,9,0,0,0\n", "frame 1: id 9 is not in frame 0"),
    ("frame,id,X,Y,Z\n0,1,0,0,0\n0,1,1,0,0\n", "frame 0: id 1 appears twice"),
    ("frame,id,X,Y,Z\n0,1,0,0,0\n2,1,0,0,0\n", "frame 1 is missing"),
    ("frame,id,X,Y,Z\n1,1,0,0,0\n", "no frame 0"),
    ("frame,id,X,Y,Z,valid\n0,1,0,nan,0,1\n", "line 2: point marked valid"),
    ("frame,id,X,Y,Z,valid\n0,1,0,inf,0,1\n", "line 2: point marked valid"),
    ("frame,id,X,Y,Z\n0,1,0,abc,0\n", "line 2: Y is not a number"),
    ("frame,id,X,Y,Z\n0,1.5,0,0,0\n", "line 2: id is not an integer"),
    ("frame,id,X,Y,Z,valid\n0,1,0,0,0,2\n", "valid must be 0 or 1"),
    ("", "empty file"),
])
def test_bad_points_files(tmp_path, text, message):
    path = tmp_path / "points.csv"
    path.write_text(text)
    with pytest.raises(InputError) as info:
        read_points_csv(path)
    assert message in str(info.value) and str(path) in str(info.value) and "\n" not in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such points file"):
        read_series(tmp_path / "none.csv")
    with pytest.raises(InputError, match="no such series file"):
        read_series(tmp_path / "none.h5")


def test_from_arrays_marks_nonfinite_invalid():
    pos = np.zeros((2, 4, 3))
    pos[1, 2] = np.inf
    s = PointSeries.from_arrays(pos)
    assert not s.valid[1, 2] and np.all(np.isnan(s.positions[1, 2]))
    with pytest.raises(InputError, match="distinct"):
        PointSeries.from_arrays(pos, ids=[1, 1, 2, 3])


def test_vtp_frames_are_lz4_compressed_and_read_back_exactly(tmp_path):
    """LZ4, not zlib (a series' VTPs were most of its output-writing time), the arrays raw (not base64, a
    third larger and slower to make), and every value survives."""
    import pyvista as pv

    from pcstrain.io.vtk import write_vtp

    rng = np.random.default_rng(0)
    mesh = pv.PolyData(rng.normal(size=(500, 3)))
    mesh.point_data["zncc"] = rng.random(500)
    mesh.point_data["id"] = np.arange(500, dtype=np.int64) + 2 ** 40
    mesh.point_data["covariance"] = rng.normal(size=(500, 9))
    path = write_vtp(mesh, tmp_path / "f.vtp")
    assert b'compressor="vtkLZ4DataCompressor"' in path.read_bytes()[:400]
    # Random doubles do not compress: in base64 they alone would be 4/3 of their bytes.
    floats = mesh.points.nbytes + 500 * 8 * 10
    assert path.stat().st_size < 1.25 * floats
    back = pv.read(path)
    assert np.array_equal(back.points, mesh.points)
    for name in ("zncc", "id", "covariance"):
        assert np.array_equal(back.point_data[name], mesh.point_data[name])


def _printf_rows(k, ids, pos, quality, valid, pair=None):
    """points.csv rows as C's printf gives them, a value at a time (the format's definition)."""
    cols = [[str(k)] * len(ids), [str(int(i)) for i in ids]]
    cols += [["" if np.isnan(x) else "%.6f" % x for x in c] for c in (*pos.T, quality)]
    cols += [[str(int(x)) for x in c] for c in ([valid] if pair is None else [valid, pair])]
    return "".join(",".join(row) + "\n" for row in zip(*cols)).encode()


def test_points_rows_match_printf_byte_for_byte():
    """Values next to a rounding half (where a scaled product rounds the wrong way), signed
    zeros, tiny values, NaN, Inf and extreme ids all come out as printf's %.6f and %d."""
    from pcstrain.io.points_files import points_csv_rows

    rng = np.random.default_rng(3)
    n = 30000
    halves = (rng.integers(-10**9, 10**9, n) + 0.5) / 1e6  # e.g. 0.0000005 lies just below or above its half
    vals = np.concatenate([rng.normal(0, 300, n), rng.normal(0, 1e-6, n), halves, rng.uniform(-1e9, 1e9, n),
                           [0.0, -0.0, 5e-7, -5e-7, 0.9999995, 999999999.9999995, 2.5e-6, -2.5e-6]])
    rng.shuffle(vals)
    N = len(vals) // 4
    pos, quality = vals[:3 * N].reshape(N, 3), vals[3 * N:4 * N].copy()
    pos[rng.random(N) < 0.1] = np.nan
    quality[rng.random(N) < 0.1] = np.nan
    ids = rng.integers(-2**63, 2**63 - 1, N)
    ids[:2] = [-2**63, 2**63 - 1]
    valid, pair = rng.random(N) < 0.5, rng.integers(0, 11, N)
    assert points_csv_rows(4, ids, pos, quality, valid) == _printf_rows(4, ids, pos, quality, valid)
    assert points_csv_rows(4, ids, pos, quality, valid, pair) == _printf_rows(4, ids, pos, quality, valid, pair)
    pos[1, 2], pos[2, 0], quality[3] = np.inf, -np.inf, 3e12
    assert points_csv_rows(0, ids, pos, quality, valid) == _printf_rows(0, ids, pos, quality, valid)
