"""pcstrain: stereo digital image correlation to 3-D point clouds to surface strain.

The public API, layer by layer (data flows one way: images -> correspondences ->
3-D points -> mesh -> strain -> reports):

- cameras and calibration: :class:`Camera`, :class:`Rig`, :class:`Cell`,
  :func:`load_rig` / :func:`save_rig` (calibration.json), board calibration
  (:func:`parse_board`, :func:`calibrate_camera`, :func:`calibrate_stereo`),
  calibration from known targets (:func:`calibrate_from_targets`), the cell-wall
  sheet (:func:`load_sheet`, :func:`calibrate_sheet_image`) and imports from other
  tools (:func:`import_calibration`);
- 3-D points: :func:`triangulate`.
"""
from pcstrain.camera.boards import calibrate_camera, calibrate_stereo, detect, parse_board
from pcstrain.camera.dlt import calibrate_from_targets
from pcstrain.camera.model import Camera
from pcstrain.camera.rig import Cell, Rig
from pcstrain.camera.sheet import calibrate_sheet_image, load_sheet
from pcstrain.errors import InputError
from pcstrain.io.calibration import load_rig, save_rig
from pcstrain.io.images import read_grey
from pcstrain.io.imports import import_calibration
from pcstrain.stereo.triangulate import triangulate

__version__ = "0.1.0"

__all__ = [
    "Camera", "Cell", "InputError", "Rig", "calibrate_camera", "calibrate_from_targets", "calibrate_sheet_image",
    "calibrate_stereo", "detect", "import_calibration", "load_rig", "load_sheet", "parse_board", "read_grey",
    "save_rig", "triangulate",
]
