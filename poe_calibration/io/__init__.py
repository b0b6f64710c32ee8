"""Files: models (YAML, URDF, DH), samples (CSV), results, reports and bags (MCAP).

What users import from here (``from poe_calibration.io import load_model``) is named in
``__all__``; each name loads its module on first use (rosbags only with a bag name, so
reading a model does not pay for it). Every reader names the file, line and field of bad
input (:mod:`poe_calibration.errors`); lengths in files are in the unit the file states.

Modules: ``model_yaml`` (MODEL.yaml), ``urdf``, ``dh`` (DH.yaml files; the DH geometry
is ``core.dh``), ``samples_csv`` (samples), ``sample_log`` (the durable session log),
``poses_csv`` (the planned poses of ``plan``), ``result`` (RESULT.yaml: the calibrated
model and its ``calibration`` section), ``report`` (the HTML report), ``format`` (how
numbers and residuals are printed), ``plots``, ``bags`` (reading rosbag2 / MCAP bags),
``cdr`` (the decoders of their messages), ``bag_writer`` (recording one), ``errors``
(:class:`BagError`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from poe_calibration._exports import lazy_exports

if TYPE_CHECKING:
    from poe_calibration.io.bag_writer import BagRecorder
    from poe_calibration.io.bags import BagInfo, open_bag, replay_bag
    from poe_calibration.io.dh import DHTable, load_dh, model_from_dh, model_to_dh, save_dh
    from poe_calibration.io.errors import BagError
    from poe_calibration.io.model_yaml import load_model, model_from_dict, model_to_dict, save_model
    from poe_calibration.io.poses_csv import read_poses_csv, write_poses_csv
    from poe_calibration.io.report import write_report
    from poe_calibration.io.result import calibration_section, save_result
    from poe_calibration.io.sample_log import SampleLog
    from poe_calibration.io.samples_csv import read_samples_csv, write_points_csv, write_samples_csv
    from poe_calibration.io.urdf import model_from_urdf, model_to_urdf, urdf_from_model

__all__ = [
    "BagError",
    "BagInfo",
    "BagRecorder",
    "DHTable",
    "SampleLog",
    "calibration_section",
    "load_dh",
    "load_model",
    "model_from_dh",
    "model_from_dict",
    "model_from_urdf",
    "model_to_dh",
    "model_to_dict",
    "model_to_urdf",
    "open_bag",
    "read_poses_csv",
    "read_samples_csv",
    "replay_bag",
    "save_dh",
    "save_model",
    "save_result",
    "urdf_from_model",
    "write_points_csv",
    "write_poses_csv",
    "write_report",
    "write_samples_csv",
]

_EXPORTS = {
    "bag_writer": ("BagRecorder",),
    "bags": ("BagInfo", "open_bag", "replay_bag"),
    "dh": ("DHTable", "load_dh", "model_from_dh", "model_to_dh", "save_dh"),
    "errors": ("BagError",),
    "model_yaml": ("load_model", "model_from_dict", "model_to_dict", "save_model"),
    "poses_csv": ("read_poses_csv", "write_poses_csv"),
    "report": ("write_report",),
    "result": ("calibration_section", "save_result"),
    "sample_log": ("SampleLog",),
    "samples_csv": ("read_samples_csv", "write_points_csv", "write_samples_csv"),
    "urdf": ("model_from_urdf", "model_to_urdf", "urdf_from_model"),
}

if not TYPE_CHECKING:  # the checkers see the imports above
    __getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
