"""Library errors name parameters (in backticks), never command-line flags; the CLI maps them to its flags."""
import ast
import re
from pathlib import Path

import numpy as np
import pytest

from pcstrain.cli import _as_flags
from pcstrain.dic.roi import roi_mask, subset_grid
from pcstrain.errors import InputError

PKG = Path(__file__).resolve().parents[1] / "pcstrain"


def _message_strings(path: Path):
    """(line, text) of every string literal that is not a docstring."""
    tree = ast.parse(path.read_text())
    docs = {id(n.body[0].value) for n in ast.walk(tree)
            if isinstance(n, (ast.Module, ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef)) and n.body
            and isinstance(n.body[0], ast.Expr) and isinstance(n.body[0].value, ast.Constant)}
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in docs:
            yield node.lineno, node.value


def test_no_library_message_names_a_flag():
    bad = [f"{p.relative_to(PKG.parent)}:{line}: {text!r}" for p in sorted(PKG.rglob("*.py")) if p.name != "cli.py"
           for line, text in _message_strings(p) if re.search(r"(?<![\w-])--[a-z]", text)]
    assert not bad, "\n".join(bad)


def test_library_names_the_parameter_and_the_cli_its_flag():
    with pytest.raises(InputError) as info:
        subset_grid(np.ones((50, 50), bool), 4, 1)
    assert str(info.value).startswith("`subset` 4:")
    assert _as_flags(str(info.value)).startswith("--subset 4:")
    with pytest.raises(InputError) as info:
        roi_mask((10, 10), rect=(5, 5, 2, 2))
    assert _as_flags(str(info.value)).startswith("--roi 5,5,2,2 is reversed")
    assert _as_flags("`image_size` WxH; `n` 4; `k`; a `b c` stays") == "--image-size WxH; --smooth 4; --spacing; a `b c` stays"
