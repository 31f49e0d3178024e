"""Every gallery example in examples/ runs and draws its figure (one PNG, not blank)."""
import ast
import runpy
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import pcstrain

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("plot_*.py"))
#: Inner modules the examples still need (ground truth and the cell's ray tracer have no public face yet).
FACES = {"pcstrain.synth", "pcstrain.optics"}  # subpackage faces the examples use (tests/test_layering.py checks their names)


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.stem)
def test_example_draws_its_figure(script, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    runpy.run_path(str(script), run_name="__main__")
    figures = list(tmp_path.glob("*.png"))
    assert len(figures) == 1, figures
    img = np.asarray(Image.open(figures[0]).convert("L"), float)
    assert img.shape[0] > 200 and img.shape[1] > 300
    assert img.std() > 20 and np.mean(img < 128) > 0.01  # drawn on, not blank


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.stem)
def test_example_uses_the_public_api(script):
    tree = ast.parse(script.read_text())
    assert ast.get_docstring(tree), "a gallery example starts with its title and what it shows"
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module.startswith("pcstrain"):
            assert node.module in FACES, node.module
        if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.value.id == "pcstrain":
            assert node.attr in pcstrain.__all__, node.attr


def test_there_is_an_example_per_stage():
    assert {p.stem for p in EXAMPLES} >= {"plot_dic_pair", "plot_refraction", "plot_cst_strain", "plot_icp",
                                          "plot_calibration"}
