import json
from pathlib import Path

from pcstrain.camera.sheet import load_sheet
from pcstrain.synth.rigs import CELL_SHEET


def test_shipped_sheet_is_the_demo_sheet():
    path = Path(__file__).resolve().parents[1] / "data" / "cell_sheet.json"
    assert json.loads(path.read_text()) == CELL_SHEET
    assert load_sheet(path).cols == CELL_SHEET["cols"]
