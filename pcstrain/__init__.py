"""pcstrain: stereo digital image correlation to 3-D point clouds to surface strain.

The public API, layer by layer (data flows one way: images -> correspondences ->
3-D points -> mesh -> strain -> reports):

- cameras and calibration: :class:`Camera`, :class:`Rig`, :class:`Cell`,
  :func:`load_rig` / :func:`save_rig` (calibration.json), board calibration
  (:func:`parse_board`, :func:`calibrate_camera`, :func:`calibrate_stereo`),
  calibration from known targets (:func:`calibrate_from_targets`), the cell-wall
  sheet (:func:`load_sheet`, :func:`calibrate_sheet_image`) and imports from other
  tools (:func:`import_calibration`);
- 2-D DIC: :class:`DICSettings`, :func:`correlate`, :class:`Reference` (prepare once,
  match many), :func:`track_series`, target dots (:func:`find_targets`, :func:`track_targets`);
- 3-D points: :func:`triangulate`, :class:`StereoReconstructor`, :func:`reconstruct_series`,
  :class:`PointSeries` (:func:`read_series`, :func:`write_points_csv`);
- strain: :func:`surface_strain`, cylinder zones (:func:`zone_strains`, :func:`secant_modulus`),
  moving averages over frames (:func:`smooth_series`) and static-test precision (:func:`static_precision`),
  contact-patch sections (:func:`section`, :func:`find_section_peaks`, :func:`force_correlation`);
- CAD: :func:`load_mesh`, :func:`compare`;
- reports: the figures of :mod:`pcstrain.render.plots`, :func:`strain_map`, :func:`write_strain_vtk`,
  :func:`animate`, :func:`write_report`.

Synthetic ground truth (rigs, scenes, renderers) lives in :mod:`pcstrain.synth`.
"""
import os

# open3d ships an older TBB than numba accepts; asking for OpenMP first avoids numba's
# warning (and its fallback) whenever both are loaded in one process.
os.environ.setdefault("NUMBA_THREADING_LAYER_PRIORITY", "omp workqueue tbb")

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
from pcstrain.analysis.contact_patch import find_section_peaks, force_correlation, section
from pcstrain.analysis.cylinder import secant_modulus, zone_strains
from pcstrain.analysis.precision import static_precision
from pcstrain.analysis.smoothing import smooth_series
from pcstrain.analysis.strain import surface_strain
from pcstrain.cad.compare import compare
from pcstrain.cad.meshes import load_mesh
from pcstrain.dic.engine import DICSettings, Reference, correlate
from pcstrain.dic.ptv import find_targets, track_targets
from pcstrain.dic.series import track_series
from pcstrain.render.animation import animate
from pcstrain.render.maps import strain_map, write_strain_vtk
from pcstrain.report import write_report
from pcstrain.series import PointSeries, read_series, write_points_csv
from pcstrain.stereo.reconstruct import StereoReconstructor
from pcstrain.stereo.series import reconstruct_series

__version__ = "0.1.0"

__all__ = [
    "Camera", "Cell", "DICSettings", "InputError", "PointSeries", "Reference", "Rig", "StereoReconstructor", "animate",
    "calibrate_camera", "calibrate_from_targets", "calibrate_sheet_image", "calibrate_stereo", "compare", "correlate",
    "detect", "find_section_peaks", "find_targets", "force_correlation", "import_calibration", "load_mesh", "load_rig",
    "load_sheet", "parse_board", "read_grey", "read_series", "reconstruct_series", "save_rig", "secant_modulus",
    "section", "strain_map", "surface_strain", "track_series", "track_targets", "triangulate", "write_points_csv",
    "write_report", "write_strain_vtk", "zone_strains", "smooth_series", "static_precision",
]
