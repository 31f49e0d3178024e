"""Start-up: ``import pcstrain`` and ``pcstrain --help`` load no heavy library; numba kernels are cached."""
import ast
import importlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import pcstrain

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "scipy", "cv2", "numba", "open3d", "pyvista", "vtk", "dask", "distributed", "matplotlib",
         "pandas", "h5py", "trimesh", "tqdm")
SUBPACKAGES = ("analysis", "cad", "camera", "design", "dic", "imaging", "io", "mesh", "optics", "pipeline", "render",
               "stereo", "synth")


def _run(code: str) -> str:
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=ROOT, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout


_LOADED = f"import json, sys; print(json.dumps(sorted({{m.split('.')[0] for m in sys.modules}} & set({HEAVY!r}))))"


def test_import_loads_no_heavy_library():
    loaded = json.loads(_run("import pcstrain, " + ", ".join(f"pcstrain.{p}" for p in SUBPACKAGES) + "\n" + _LOADED))
    assert loaded == []


def test_import_time_of_the_package_itself():
    # -X importtime reports each module's own cumulative import time (us), not the interpreter's start-up.
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    err = subprocess.run([sys.executable, "-X", "importtime", "-c", "import pcstrain"], capture_output=True,
                         text=True, env=env, cwd=ROOT, timeout=60).stderr
    total = [int(line.split("|")[1]) for line in err.splitlines() if line.rstrip().endswith("| pcstrain")]
    assert len(total) == 1 and total[0] < 300_000, err[-2000:]


def test_help_loads_no_heavy_library():
    code = ("from pcstrain.cli import main\ntry:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
            + _LOADED.replace("print(", "print('@@' + "))
    out = _run(code)
    assert "reconstruct" in out  # the help text itself was printed
    assert json.loads(out.split("@@")[1]) == []


def test_calibrate_import_loads_neither_opencv_nor_numba(tmp_path):
    # A VIC-3D cal.xml with lens distortion: converting it needs numpy and the XML parser only.
    cams = "".join(f'<camera id="{i}">640 512 2400 2400 0 -0.12 0.05 0<orientation>0 {a} 0 {tx} 0 0</orientation>'
                   "</camera>" for i, (a, tx) in enumerate(((0, 0), (-14, 150))))
    xml = tmp_path / "cal.xml"
    xml.write_text(f'<project><cameras>{cams}</cameras><polygonmask width="1280" height="1024"/></project>')
    out = _run(f"from pcstrain.cli import main\ntry:\n    main(['-q', 'calibrate', 'import', {str(xml)!r}, '-o', "
               f"{str(tmp_path / 'calibration.json')!r}])\nexcept SystemExit as e:\n    assert not e.code, e.code\n"
               + _LOADED)
    assert json.loads(out) == ["numpy"]
    assert json.loads((tmp_path / "calibration.json").read_text())["cameras"]["cam1"]["image_size"] == [1280, 1024]


@pytest.mark.parametrize("extra, needle", [([], "no such image file"), (["--roi", "1,2"], "--roi")])
def test_dic_refuses_bad_input_before_numba_starts(tmp_path, extra, needle):
    (tmp_path / "cur.png").write_bytes(b"")
    argv = ["dic", str(tmp_path / "ref.png"), str(tmp_path / "cur.png"), "-o", str(tmp_path / "o.csv"), *extra]
    if extra:
        (tmp_path / "ref.png").write_bytes(b"")
    code = ("import contextlib, io\nfrom pcstrain.cli import main\nerr = io.StringIO()\n"
            f"with contextlib.redirect_stderr(err):\n    try:\n        main({argv!r})\n    except SystemExit as e:\n"
            "        assert e.code == 2, e.code\nprint(err.getvalue())\n" + _LOADED.replace("print(", "print('@@' + "))
    out = _run(code)
    assert needle in out.split("@@")[0]
    assert not {"numba", "scipy"} & set(json.loads(out.split("@@")[1]))


def test_every_public_name_still_resolves():
    for name in pcstrain.__all__:
        assert getattr(pcstrain, name) is not None, name
    assert pcstrain.load_rig is importlib.import_module("pcstrain.io.calibration").load_rig
    assert set(pcstrain.__all__) <= set(dir(pcstrain))
    for pkg in SUBPACKAGES:
        mod = importlib.import_module(f"pcstrain.{pkg}")
        for name in mod.__all__:
            assert getattr(mod, name) is not None, f"pcstrain.{pkg}.{name}"
    assert pcstrain.io.vtk.write_strain_vtk is pcstrain.write_strain_vtk  # submodules as attributes
    with pytest.raises(AttributeError, match="no_such_name"):
        pcstrain.no_such_name  # noqa: B018


def test_every_numba_kernel_is_cached_on_disk():
    # Compilation is paid once per installation, never once per run.
    missing = []
    for path in (ROOT / "pcstrain").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and ast.unparse(node.func) in ("numba.njit", "njit", "numba.jit", "jit"):
                if not any(k.arg == "cache" and ast.unparse(k.value) == "True" for k in node.keywords):
                    missing.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert not missing


def test_a_second_process_loads_kernels_from_the_cache():
    import numpy as np

    from pcstrain.camera.undistort import undistort_kernel

    undistort_kernel(np.zeros((3, 2)), 0, np.full(12, 0.01))  # fills the cache if this checkout has none yet
    out = _run("import numpy as np\nfrom pcstrain.camera.undistort import undistort_kernel as k\n"
               "k(np.zeros((3, 2)), 0, np.full(12, 0.01))\n"
               "print(sum(k.stats.cache_misses.values()), sum(k.stats.cache_hits.values()))")
    assert tuple(map(int, out.split())) == (0, 1)



_TINY_DIC = """
import numpy as np, cv2, numba
import pcstrain.dic.icgn as a, pcstrain.dic.interpolation as b
from pcstrain.dic.engine import DICSettings, correlate
ref = cv2.GaussianBlur(np.random.default_rng(0).uniform(0, 255, (96, 96)), (0, 0), 1.2)
cur = np.roll(ref, (1, 2), axis=(0, 1))
for order in (1, 2):
    res = correlate(ref, cur, DICSettings(subset=15, step=8, order=order))
    assert res.valid.mean() > 0.9, res.summary()
ds = [f for m in (a, b) for f in vars(m).values() if isinstance(f, numba.core.dispatcher.Dispatcher)]
print(sum(sum(d.stats.cache_misses.values()) for d in ds), sum(sum(d.stats.cache_hits.values()) for d in ds))
"""


def test_a_second_process_loads_the_dic_kernels_from_the_cache():
    # The first process compiles what this checkout's cache lacks; a second one compiles nothing.
    _run(_TINY_DIC)
    misses, hits = map(int, _run(_TINY_DIC).split())
    assert misses == 0 and hits >= 6  # prefilter rows, columns; texture, reference factors; icgn, propagate


@pytest.mark.parametrize("given, expected", [(None, "PASSIVE"), ("ACTIVE", "ACTIVE")])
def test_openmp_threads_sleep_between_parallel_waves_unless_told(given, expected):
    # Set before numba's OpenMP runtime loads (it reads the policy once); a user's own setting is kept.
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    env["PYTHONPATH"] = str(ROOT)
    if given:
        env["OMP_WAIT_POLICY"] = given
    out = subprocess.run([sys.executable, "-c", "import os, pcstrain; print(os.environ['OMP_WAIT_POLICY'])"],
                         capture_output=True, text=True, env=env, cwd=ROOT, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == expected
