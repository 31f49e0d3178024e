"""`pcstrain contact-patch`: sections, peaks, maps, force correlation and stiffness from a strain.csv."""
import json

import numpy as np
import pandas as pd
import pytest

from pcstrain.cli import main

K = -0.003  # centre strain per kN
LOADS = np.array([0.0, 2.0, 4.0])


def _patch(s, q, load):
    return K * load * (1 - 2 * s * s) * np.exp(-s * s - q * q)


@pytest.fixture
def patch_files(tmp_path):
    """A plane strain.csv of the app's patch field (half-lengths 12 and 20 mm) and its force.csv."""
    rng = np.random.default_rng(4)
    x, y = np.meshgrid(np.arange(-36.0, 36.1, 1.5), np.arange(-24.0, 24.1, 1.5))
    x, y = x.ravel(), y.ravel()
    rows = []
    for k, load in enumerate(LOADS):
        e = _patch(x / 12, y / 20, load) + rng.normal(0, 2e-5, x.size)
        rows.append(pd.DataFrame({"frame": k, "id": np.arange(x.size), "X": x, "Y": y, "Z": 0.05 * x,
                                  "e_xx": e, "e_yy": 0.3 * e, "e_xy": 0.0}))
    df = pd.concat(rows)
    df.loc[(df.frame == 2) & (df.id == 5), ["e_xx", "e_yy", "e_xy"]] = np.nan  # a lost point
    df.to_csv(tmp_path / "strain.csv", index=False, na_rep="")
    pd.DataFrame({"frame": np.arange(len(LOADS)), "force_kn": LOADS, "deflection_mm": 5 * LOADS}).to_csv(
        tmp_path / "force.csv", index=False)
    return tmp_path


def test_contact_patch_command_finds_the_patch_and_its_load(patch_files, capsys):
    out = patch_files / "cp"
    main(["contact-patch", "--strain", str(patch_files / "strain.csv"), "-o", str(out), "--band", "-2:2",
          "--force", str(patch_files / "force.csv")])
    assert "R^2" in capsys.readouterr().out
    summary = json.loads((out / "contact_patch.json").read_text())
    # Strain at the patch centre (a gauge at 0 mm) follows the load: 5-point average over 1.5 mm points.
    centre = np.array(summary["at_origin"]["e_xx"])
    assert centre == pytest.approx(K * LOADS, abs=2e-4 * LOADS.max())
    fit = summary["force_correlation"]["e_xx_at_origin"]
    assert fit["r2"] > 0.999 and fit["slope"] == pytest.approx(1 / K, rel=0.05)
    assert summary["vertical_stiffness_per_mm"] == pytest.approx(0.2)  # 1 kN per 5 mm
    peaks = pd.read_csv(out / "peaks.csv")
    last = peaks[(peaks.frame == 2) & (peaks.component == "e_xx")]
    # The compressed centre (a minimum at 0) between two stretched edges (maxima at +-1.22 half-lengths).
    assert list(last.sort_values("s_mm").kind) == ["max", "min", "max"]
    assert last.sort_values("s_mm").s_mm.to_numpy() == pytest.approx([-12 * 1.2247, 0, 12 * 1.2247], abs=1.5)
    sections = pd.read_csv(out / "sections.csv")
    assert set(sections.component) == {"e_xx", "e_yy"}
    assert sections[(sections.frame == 2) & (sections.id == 5)].raw.isna().all()  # lost stays lost
    assert (out / "maps" / "e_xx_02.png").stat().st_size > 1000 and (out / "section_e_xx.png").is_file()


@pytest.mark.parametrize("args, message", [
    (["--band", "2:1"], "--band"),
    (["--band", "a"], "--band"),
    (["--force", "missing.csv"], "missing.csv"),
])
def test_contact_patch_bad_input_is_one_line(patch_files, capsys, args, message):
    argv = ["contact-patch", "--strain", str(patch_files / "strain.csv"), "-o", str(patch_files / "cp")]
    argv += [a if a != "missing.csv" else str(patch_files / a) for a in args]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code != 0
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) <= 3


def test_dic_contrast_window_and_zncc_min_are_options(tmp_path):
    """The paper's local contrast rescaling as a `dic` option: one half of the pair lit at a
    fifth of the other's contrast (ZNCC is blind to that), shifted 0.4 px; both options reach
    the engine and the shift is found either way."""
    import cv2

    from pcstrain.synth.speckle import Speckle, render_speckle

    sp = Speckle.random(160, 160, radius=2.0, seed=1)
    rng = np.random.default_rng(0)
    ref = render_speckle(sp, 160, 160, rng=rng).astype(float)
    cur = render_speckle(sp, 160, 160, lambda x, y: (x - 0.4, y), rng=rng).astype(float)
    cur[:, 80:] = 100 + (cur[:, 80:] - 100) * 0.2
    cv2.imwrite(str(tmp_path / "a.png"), ref.astype(np.uint8))
    cv2.imwrite(str(tmp_path / "b.png"), np.clip(cur, 0, 255).astype(np.uint8))
    for extra in ([], ["--contrast-window", "21", "--zncc-min", "0.8"]):
        out = tmp_path / f"f{len(extra)}.csv"
        main(["dic", str(tmp_path / "a.png"), str(tmp_path / "b.png"), "-o", str(out), "--subset", "21", "--step", "20"]
             + extra)
        df = pd.read_csv(out)
        assert df.valid.mean() > 0.9
        assert np.median(df.u[df.valid == 1]) == pytest.approx(0.4, abs=0.02)
    with pytest.raises(SystemExit) as exc:
        main(["dic", str(tmp_path / "a.png"), str(tmp_path / "b.png"), "-o", str(tmp_path / "x.csv"),
              "--contrast-window", "1"])
    assert exc.value.code != 0 and not (tmp_path / "x.csv").exists()
