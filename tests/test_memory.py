"""Memory bounds that hold whatever the machine's load: peak RSS of small steps in fresh processes."""
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _peak_growth_mb(imports: str, code: str, *args: str) -> float:
    """MB by which the peak RSS of a fresh process exceeds its RSS after ``imports`` while it runs ``code``
    (VmHWM, the program's own: ru_maxrss would hold this process's size at the fork)."""
    script = (f"import os, sys\nimport numpy as np, cv2\n{imports}\n"
              "before = int(open('/proc/self/statm').read().split()[1]) * os.sysconf('SC_PAGE_SIZE') / 2**20\n"
              f"{code}\nprint(int(open('/proc/self/status').read().split('VmHWM:')[1].split()[0]) / 1024 - before)\n")
    out = subprocess.run([sys.executable, "-c", script, *args], capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    return float(out.stdout.split()[-1])


def test_read_grey_holds_one_copy_of_the_image(tmp_path):
    # OpenCV left to allocate decodes into its own buffer and copies it out: twice the image at the peak.
    path = tmp_path / "big.png"
    cv2.imwrite(str(path), np.full((6000, 10000), 7, np.uint8))  # 60 MB decoded, a small file
    grown = _peak_growth_mb("from pcstrain.io.images import read_grey\nfrom PIL import Image; Image.init()  # the header reader's imports",
                           "img = read_grey(sys.argv[1], native=True); assert img.shape == (6000, 10000)", str(path))
    assert grown < 1.3 * 60, grown


def test_sift_features_tile_by_tile_hold_a_fraction_of_the_frame():
    # SIFT's scale space of a whole 1 MP frame is ~190 MB (over 400 MB at 2 MP); tiles of 512 px hold ~80 MB.
    grown = _peak_growth_mb("from pcstrain.stereo.matching import _features",
                            "rng = np.random.default_rng(0)\n"
                            "img = cv2.GaussianBlur((rng.random((1024, 1024)) * 255).astype(np.uint8), (0, 0), 1.5)\n"
                            "pts, des = _features(img); assert len(pts) > 1000")
    assert grown < 130, grown


def test_tiled_features_are_the_whole_images():
    from scipy.spatial import cKDTree

    from pcstrain.stereo.matching import MAX_FEATURES, _features

    rng = np.random.default_rng(1)
    img = cv2.GaussianBlur((rng.random((300, 800)) * 255).astype(np.uint8), (0, 0), 1.5)
    pts, des = _features(img)
    kps, whole = cv2.SIFT_create(nfeatures=MAX_FEATURES).detectAndCompute(img, None)
    # Nearly every whole-image keypoint is found at the same place with the same descriptor (a place
    # can hold several keypoints, one per dominant orientation: the closest descriptor among them).
    dist, near = cKDTree(pts).query(np.array([k.pt for k in kps]), k=4)
    same = (dist < 1e-3) & (np.linalg.norm(whole[:, None, :] - des[near], axis=2) < 1.0)
    assert same.any(axis=1).mean() > 0.95, same.any(axis=1).mean()
    assert abs(len(pts) - len(kps)) < 0.05 * len(kps)


def test_a_damaged_grey_png_is_refused_not_returned_undecoded(tmp_path):
    # OpenCV hands back an array it was given even when the data do not decode: it must not be read as an image.
    import pytest

    from pcstrain.errors import InputError
    from pcstrain.io.images import read_grey

    path = tmp_path / "damaged.png"
    cv2.imwrite(str(path), (np.random.default_rng(0).random((300, 400)) * 255).astype(np.uint8))
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one byte of the pixel data
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match="damaged.png"):
        read_grey(path)


def test_the_propagation_index_map_spans_the_points_not_the_image():
    # Over the whole grid, a 300 px ROI of a 10240 px image at step 10 held an 8 MB map (52 MB at step 4).
    from pcstrain.dic.roi import roi_mask, subset_grid

    grid = subset_grid(roi_mask((10240, 10240), rect=(5000, 5000, 5299, 5299)), 31, 10)
    imap, rows, cols = grid.index_map()
    assert imap.shape == (rows.max() + 1, cols.max() + 1) and imap.size <= 30 * 30, imap.shape
    assert (imap[rows, cols] == np.arange(len(grid.rows))).all() and (imap >= 0).sum() == len(grid.rows)
    # Neighbours in the map are neighbours in the grid.
    assert ((grid.rows - rows) == grid.rows[0] - rows[0]).all() and ((grid.cols - cols) == grid.cols[0] - cols[0]).all()


def test_a_grey_png_cut_or_damaged_anywhere_is_refused(tmp_path):
    # Decoded into a given array, OpenCV returns it undecoded when its header reader fails: a file cut
    # inside the first data chunk or a damaged IHDR came back as uninitialised memory.
    import pytest

    from pcstrain.errors import InputError
    from pcstrain.io.images import read_grey

    img = (np.random.default_rng(0).random((300, 400)) * 255).astype(np.uint8)
    good = tmp_path / "good.png"
    cv2.imwrite(str(good), img)
    data = good.read_bytes()
    assert (read_grey(good, native=True) == img).all()
    cases = {f"cut{n}": data[:n] for n in (60, 400, 5000, len(data) // 2, len(data) - 20)}
    cases |= {f"flip{n}": data[:n] + bytes([data[n] ^ 0xFF]) + data[n + 1:] for n in (17, 25, 5000, len(data) // 2)}
    for name, damaged in cases.items():
        path = tmp_path / f"{name}.png"
        path.write_bytes(damaged)
        with pytest.raises(InputError, match=f"{name}.png"):
            read_grey(path, native=True)


def test_dic_with_a_mask_holds_no_float_copy_of_it(tmp_path):
    # The mask was read as float64: eight times an 8-bit mask, on top of the image and the region.
    n = 2000
    rng = np.random.default_rng(2)
    ref = cv2.GaussianBlur((rng.random((n, n)) * 255).astype(np.uint8), (0, 0), 1.5)
    cv2.imwrite(str(tmp_path / "ref.png"), ref)
    cv2.imwrite(str(tmp_path / "cur.png"), np.roll(ref, (1, 2), axis=(0, 1)))
    mask = np.zeros((n, n), np.uint8)
    mask[1400:1600, 1400:1600] = 255
    cv2.imwrite(str(tmp_path / "mask.png"), mask)
    warm = ("from pcstrain.cli import main\nimport typer._adapters\nfrom PIL import Image; Image.init()\n"
            "from pcstrain.dic.engine import DICSettings, correlate\n"  # numba's kernels, loaded before the baseline
            "img = cv2.GaussianBlur(np.random.default_rng(0).uniform(0, 255, (96, 96)), (0, 0), 1.2)\n"
            "correlate(img, np.roll(img, 1, axis=1), DICSettings(subset=15, step=8))")
    run = ("try:\n    main(['-q', 'dic', sys.argv[1] + '/ref.png', sys.argv[1] + '/cur.png', '-o', sys.argv[1] + '/o.csv',"
           " '--mask', sys.argv[1] + '/mask.png'])\nexcept SystemExit as e:\n    assert not e.code, e.code")
    grown = _peak_growth_mb(warm, run, str(tmp_path))
    assert (tmp_path / "o.csv").exists()
    # One 8-bit image, the 8-bit mask and its boolean region, 3 x 4 MB, and ~5 MB of the command's own
    # (measured 17 MB; a float64 mask alone is 32 MB, and the run grew by 44 MB with it).
    assert grown < 10 + 3.5 * n * n / 2**20, grown


def test_read_grey_of_every_png_kind_is_opencvs_decoding(tmp_path):
    # Grey PNGs go into an array sized from their header; the others through OpenCV alone: the same pixels.
    from pcstrain.io.images import read_grey

    rng = np.random.default_rng(3)
    kinds = {"grey8": rng.integers(0, 256, (37, 53), dtype=np.uint8),
             "grey16": rng.integers(0, 65536, (37, 53), dtype=np.uint16),
             "bgr": rng.integers(0, 256, (37, 53, 3), dtype=np.uint8),
             "bgra16": rng.integers(0, 65536, (37, 53, 4), dtype=np.uint16)}
    for name, img in kinds.items():
        path = tmp_path / f"{name}.png"
        cv2.imwrite(str(path), img)
        want = img if img.ndim == 2 else cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY if img.shape[2] == 4 else
                                                      cv2.COLOR_BGR2GRAY)
        got = read_grey(path, native=True)
        assert got.dtype == want.dtype and (got == want).all(), name


def test_a_png_claiming_more_pixels_than_can_be_held_is_refused(tmp_path):
    # A sound header of 60000^2 px made OpenCV raise its own error; of 200000^2, the array for it failed.
    import struct
    import zlib

    import pytest

    from pcstrain.errors import InputError
    from pcstrain.io.images import read_grey

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    for side in (60000, 200000):
        path = tmp_path / f"huge{side}.png"
        path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", side, side, 8, 0, 0, 0, 0))
                         + chunk(b"IDAT", zlib.compress(bytes(1000))) + chunk(b"IEND", b""))
        with pytest.raises(InputError, match=f"huge{side}.png"):
            read_grey(path, native=True)


def test_dic_of_a_small_roi_holds_no_decoded_image_when_numba_starts(tmp_path):
    # Beside numba's ~150 MB a full 10240^2 image was a third of the peak: both images are decoded
    # before it starts, and one far larger than the ROI is then read from a file-backed map.
    n = 6000
    tile = cv2.GaussianBlur((np.random.default_rng(4).random((1000, 1000)) * 255).astype(np.uint8), (0, 0), 1.5)
    ref = np.tile(tile, (n // 1000, n // 1000))
    cv2.imwrite(str(tmp_path / "ref.png"), ref, [cv2.IMWRITE_PNG_COMPRESSION, 1])
    cv2.imwrite(str(tmp_path / "cur.png"), np.roll(ref, (1, 2), axis=(0, 1)), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    script = (
        "import sys\nfrom pcstrain.cli import main\nimport typer._adapters, pcstrain.io.images, pcstrain.dic.roi\n"
        "anon = lambda: int(open('/proc/self/status').read().split('RssAnon:')[1].split()[0]) / 1024\n"
        "seen = {}\n"
        "sys.addaudithook(lambda event, args: event == 'import' and args[0] == 'numba' and seen.setdefault('numba', anon()))\n"
        "before = anon()\n"
        "try:\n    main(['-q', 'dic', sys.argv[1] + '/ref.png', sys.argv[1] + '/cur.png', '-o', sys.argv[1] + '/o.csv',"
        " '--roi', '3000,3000,3199,3199'])\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
        "print(seen['numba'] - before)\n")
    out = subprocess.run([sys.executable, "-c", script, str(tmp_path)], capture_output=True, text=True, check=True,
                         env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    grown = float(out.stdout.split()[-1])
    assert (tmp_path / "o.csv").exists()
    # Held in memory, one image alone is 34 MB; what remains is the ROI's rows of the region mask (1 MB)
    # and the decoder's and allocator's leftovers.
    assert grown < 0.25 * n * n / 2**20, grown
