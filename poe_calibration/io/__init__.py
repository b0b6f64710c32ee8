"""Files: models (YAML, URDF, DH), samples (CSV), results, reports and bags (MCAP).

What users import from here (``from poe_calibration.io import load_model``) is the
``if TYPE_CHECKING:`` block of imports below, which is also ``__all__``; each name loads
its module on first use (rosbags only with a bag name, so reading a model does not pay
for it). Every reader names the file, line and field of bad
input (:mod:`poe_calibration.errors`); lengths in files are in the unit the file states.

Modules: ``model_yaml`` (MODEL.yaml), ``urdf``, ``dh`` (DH.yaml files; the DH geometry
is ``core.model.dh``), ``samples_csv`` (samples), ``sample_log`` (the durable session log),
``poses_csv`` (the planned poses of ``plan``), ``result`` (RESULT.yaml: the calibrated
model and its ``calibration`` section), ``report`` (the HTML report), ``format`` (how
numbers and residuals are printed), ``plots``, ``bags`` (reading rosbag2 / MCAP bags),
``cdr`` (the decoders of their messages), ``bag_writer`` (recording one).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from poe_calibration._exports import lazy_exports

if TYPE_CHECKING:
    from poe_calibration.io.bag_writer import BagRecorder as BagRecorder
    from poe_calibration.io.bags import BagInfo as BagInfo
    from poe_calibration.io.bags import open_bag as open_bag
    from poe_calibration.io.bags import replay_bag as replay_bag
    from poe_calibration.io.dh import DHTable as DHTable
    from poe_calibration.io.dh import load_dh as load_dh
    from poe_calibration.io.dh import model_from_dh as model_from_dh
    from poe_calibration.io.dh import model_to_dh as model_to_dh
    from poe_calibration.io.dh import save_dh as save_dh
    from poe_calibration.io.errors import BagError as BagError
    from poe_calibration.io.model_yaml import load_model as load_model
    from poe_calibration.io.model_yaml import model_from_dict as model_from_dict
    from poe_calibration.io.model_yaml import model_to_dict as model_to_dict
    from poe_calibration.io.model_yaml import save_model as save_model
    from poe_calibration.io.poses_csv import read_poses_csv as read_poses_csv
    from poe_calibration.io.poses_csv import write_poses_csv as write_poses_csv
    from poe_calibration.io.report import write_report as write_report
    from poe_calibration.io.result import calibration_section as calibration_section
    from poe_calibration.io.result import save_result as save_result
    from poe_calibration.io.sample_log import SampleLog as SampleLog
    from poe_calibration.io.samples_csv import read_samples_csv as read_samples_csv
    from poe_calibration.io.samples_csv import write_points_csv as write_points_csv
    from poe_calibration.io.samples_csv import write_samples_csv as write_samples_csv
    from poe_calibration.io.urdf import model_from_urdf as model_from_urdf
    from poe_calibration.io.urdf import model_to_urdf as model_to_urdf
    from poe_calibration.io.urdf import urdf_from_model as urdf_from_model

if not TYPE_CHECKING:  # __all__ and the lazy loading: the imports above, read once
    __getattr__, __dir__, __all__ = lazy_exports(__name__)
