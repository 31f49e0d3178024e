"""The package's layers, from its imports: data flows one way and nothing reaches back up.

Bottom to top: the library core (every subpackage but io and pipeline, with errors, _atomic
and _lazy under all of it), then io (files in and out), then pipeline (runs), then the command
line. Every import counts: module level, inside functions, and the names a package's lazy
``attach`` table loads. apps/ and examples/ use the public faces only: ``pcstrain`` and the
subpackages, by the names their ``__all__`` lists.
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "pcstrain"
LAYERS = {"core": 0, "io": 1, "pipeline": 2, "cli": 3}


def _module_name(path: Path, root: Path = ROOT) -> str:
    parts = list(path.relative_to(root).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module: str) -> int:
    parts = module.split(".")
    if len(parts) == 1:
        return LAYERS["cli"]  # the top-level face (its lazy table may name any layer)
    if parts[1] in ("cli", "__main__"):
        return LAYERS["cli"]
    return LAYERS.get(parts[1], LAYERS["core"])


def _attach_table(tree: ast.Module) -> dict[str, str]:
    """The ``attach(__name__, {...})`` table of a lazy package: public name -> module (relative)."""
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "attach" and len(node.args) == 2:
            return ast.literal_eval(node.args[1])
    return {}


def _imports(path: Path, root: Path = ROOT) -> list[tuple[int, str, tuple[str, ...]]]:
    """(line, module, names) of every import in a file, lazy ones included."""
    tree = ast.parse(path.read_text())
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name, ()) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module, tuple(a.name for a in node.names)))
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "import_module" and node.args
              and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str)):
            out.append((node.lineno, node.args[0].value, ()))
    if path.name == "__init__.py":
        package = _module_name(path, root)
        out += [(0, f"{package}.{mod}", (name,)) for name, mod in _attach_table(tree).items()]
    return out


def _targets(module: str, names: tuple[str, ...], root: Path) -> list[str]:
    """The pcstrain modules an import reaches (``from pcstrain import io`` reaches pcstrain.io)."""
    if module != "pcstrain" and not module.startswith("pcstrain."):
        return []
    subpackages = {p.name for p in (root / "pcstrain").iterdir() if (p / "__init__.py").is_file()} | {"cli"}
    if module == "pcstrain":
        return [f"pcstrain.{n}" for n in names if n in subpackages]
    return [module]


def layer_violations(root: Path = ROOT) -> list[str]:
    """Every import of a higher layer from a lower one in ``root``'s package."""
    bad = []
    for path in sorted((root / "pcstrain").rglob("*.py")):
        here = _module_name(path, root)
        for line, module, names in _imports(path, root):
            for target in _targets(module, names, root):
                if _layer(target) > _layer(here):
                    bad.append(f"{path.relative_to(root)}:{line}: {here} imports {target}")
    return bad


def _public_faces() -> dict[str, set[str]]:
    """Public module -> the names it exports (``pcstrain`` and every subpackage)."""
    faces = {}
    for init in [PKG / "__init__.py", *sorted(PKG.glob("*/__init__.py"))]:
        name = _module_name(init)
        faces[name] = set(_attach_table(ast.parse(init.read_text())))
    faces["pcstrain"] |= {n.split(".")[1] for n in faces if n != "pcstrain"}  # subpackages as attributes
    return faces


def face_violations(folders=("apps", "examples")) -> list[str]:
    """Imports in apps/ and examples/ of anything but the public faces and the names they export."""
    faces = _public_faces()
    bad = []
    for folder in folders:
        for path in sorted((ROOT / folder).rglob("*.py")):
            for line, module, names in _imports(path):
                if not module.startswith("pcstrain"):
                    continue
                where = f"{path.relative_to(ROOT)}:{line}"
                if module not in faces:
                    bad.append(f"{where}: imports the inner module {module}")
                    continue
                bad += [f"{where}: {module}.{n} is not in its __all__" for n in names if n not in faces[module]]
    return bad


def test_no_import_reaches_up_a_layer():
    bad = layer_violations()
    assert not bad, "upward imports:\n" + "\n".join(bad)


def test_apps_and_examples_use_only_the_public_faces():
    bad = face_violations()
    assert not bad, "\n".join(bad)


def test_the_walk_sees_every_kind_of_import(tmp_path):
    # A lazy import inside a function, a from-import of a subpackage and importlib each count;
    # the same imports one layer up do not.
    pkg = tmp_path / "pcstrain"
    for sub in ("mesh", "io", "pipeline"):
        (pkg / sub).mkdir(parents=True)
        (pkg / sub / "__init__.py").write_text("")
    (pkg / "__init__.py").write_text("")
    (pkg / "mesh" / "a.py").write_text("def f():\n    from pcstrain.io.tables import read_table\n"
                                       "    from pcstrain import pipeline\n")
    (pkg / "io" / "b.py").write_text("import importlib\nimport pcstrain.mesh.a\nimport pcstrain.cli\n"
                                     "importlib.import_module('pcstrain.pipeline.run')\n")
    (pkg / "pipeline" / "c.py").write_text("from pcstrain.io import tables\nfrom pcstrain import io, mesh\n")
    bad = layer_violations(tmp_path)
    assert sorted(b.split(": ", 1)[1] for b in bad) == [
        "pcstrain.io.b imports pcstrain.cli",
        "pcstrain.io.b imports pcstrain.pipeline.run",
        "pcstrain.mesh.a imports pcstrain.io.tables",
        "pcstrain.mesh.a imports pcstrain.pipeline",
    ]


@pytest.mark.parametrize("text, ok", [
    ("import pcstrain\nfrom pcstrain.render import animate\nfrom pcstrain import render\n", True),
    ("from pcstrain.render.plots import load_plot\n", False),
    ("import pcstrain.render.plots\n", False),
    ("from pcstrain.render import no_such_name\n", False),
])
def test_face_rule_tells_public_from_inner(tmp_path, monkeypatch, text, ok):
    import test_layering

    faces = _public_faces()  # the real package's
    (tmp_path / "apps").mkdir()
    (tmp_path / "apps" / "x.py").write_text(text)
    monkeypatch.setattr(test_layering, "ROOT", tmp_path)
    monkeypatch.setattr(test_layering, "_public_faces", lambda: faces)
    assert (face_violations(("apps",)) == []) == ok
