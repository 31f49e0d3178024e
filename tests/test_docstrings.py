"""Every callable a subpackage exports has a numpydoc docstring with a Parameters section,
and a Returns section when it returns something (classes: their parameters or attributes)."""
import importlib
import inspect
import re

import pytest

SUBPACKAGES = ("analysis", "cad", "camera", "design", "dic", "imaging", "io", "mesh", "optics", "pipeline", "render",
               "stereo", "synth")


def _exported():
    for pkg in SUBPACKAGES:
        module = importlib.import_module(f"pcstrain.{pkg}")
        for name in module.__all__:
            obj = getattr(module, name)
            if callable(obj):
                yield f"pcstrain.{pkg}.{name}", obj


def _sections(doc: str) -> set[str]:
    return set(re.findall(r"^(\w[\w ]*)\n-{3,}$", doc, re.M))


def test_every_export_is_checked():
    assert len(list(_exported())) >= 60


@pytest.mark.parametrize("name, obj", list(_exported()), ids=[name for name, _ in _exported()])
def test_numpydoc_sections(name, obj):
    doc = inspect.getdoc(obj) or ""
    sections = _sections(doc)
    if inspect.isclass(obj):
        assert sections & {"Parameters", "Attributes"}, f"{name}: no Parameters or Attributes section"
        return
    assert "Parameters" in sections, f"{name}: no Parameters section"
    returns = inspect.signature(obj).return_annotation
    if returns not in (None, "None", inspect.Signature.empty):
        assert sections & {"Returns", "Yields"}, f"{name}: returns {returns} but has no Returns section"


def test_the_section_parser_reads_numpydoc():
    doc = "Summary.\n\nParameters\n----------\nx : int\n\nReturns\n-------\nint\n"
    assert _sections(doc) == {"Parameters", "Returns"}
    assert _sections("Summary.\nParameters: x\n") == set()
