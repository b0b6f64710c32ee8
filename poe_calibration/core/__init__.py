"""The calibration maths, pure numpy/scipy: models, kinematics, the fit, its analyses.

What users import from here (``from poe_calibration.core import Model, Samples``) is
the ``if TYPE_CHECKING:`` block of imports below, which is also ``__all__``; each name
loads its module on first use. The rest of each module is internal. Two exceptions by
name: the identification itself is ``poe_calibration.core.fit.identify.identify`` (the
function has its module's name, which a package attribute cannot hold for both), and
the SE(3) helpers are the module ``poe_calibration.core.spatial.se3`` (exp, log, adjoint, ...
of eqs. (1)-(5)).

Modules: ``model`` (the POE model: joints' twists, tool, targets, eq. (1)),
``kinematics`` (the forward kinematics ``Chain``), ``samples``, ``identify`` (the
Adjoint-error fit, section III), ``bases`` and ``jacobian`` (error basis, eq. (17)),
``constraints``, ``noise``, ``metrics``, ``frames``, ``planning``, ``robust``,
``uncertainty``, ``identifiability``, ``simulate``, ``dh`` (DH / modified-DH tables ↔
POE models), ``compare`` (a calibrated model's axis and tool changes from its
nominal), ``sanity`` (checks of the samples before a fit), ``diagnosis`` (warnings
after it); ``errors`` (the error hierarchy, re-exported by
:mod:`poe_calibration.errors`), ``blas`` (the BLAS thread limit) and ``compat``
(numpy/scipy version differences, in one place).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from poe_calibration._exports import lazy_exports

if TYPE_CHECKING:
    from poe_calibration.core.analysis.diagnosis import fit_warnings as fit_warnings
    from poe_calibration.core.analysis.holdout import HeldOut as HeldOut
    from poe_calibration.core.analysis.holdout import hold_out as hold_out
    from poe_calibration.core.analysis.identifiability import rank_of as rank_of
    from poe_calibration.core.analysis.metrics import Evaluation as Evaluation
    from poe_calibration.core.analysis.metrics import TargetErrors as TargetErrors
    from poe_calibration.core.analysis.metrics import evaluate as evaluate
    from poe_calibration.core.analysis.metrics import four_point_error as four_point_error
    from poe_calibration.core.analysis.uncertainty import Covariance as Covariance
    from poe_calibration.core.analysis.uncertainty import ModelChoice as ModelChoice
    from poe_calibration.core.analysis.uncertainty import compare_methods as compare_methods
    from poe_calibration.core.analysis.uncertainty import covariance as covariance
    from poe_calibration.core.analysis.uncertainty import predicted_accuracy as predicted_accuracy
    from poe_calibration.core.choice.robust import Outlier as Outlier
    from poe_calibration.core.choice.robust import find_outliers as find_outliers
    from poe_calibration.core.choice.robust import robust_identify as robust_identify
    from poe_calibration.core.fit.identify import Options as Options
    from poe_calibration.core.fit.identify import ResidualStats as ResidualStats
    from poe_calibration.core.fit.identify import Result as Result
    from poe_calibration.core.fit.identify import residual_stats as residual_stats
    from poe_calibration.core.measurement.frames import FramesEstimate as FramesEstimate
    from poe_calibration.core.measurement.frames import apply_frames as apply_frames
    from poe_calibration.core.measurement.frames import estimate_frames as estimate_frames
    from poe_calibration.core.measurement.noise import Noise as Noise
    from poe_calibration.core.measurement.samples import Samples as Samples
    from poe_calibration.core.measurement.sanity import check_samples as check_samples
    from poe_calibration.core.model.kinematics import Chain as Chain
    from poe_calibration.core.model.model import Constraint as Constraint
    from poe_calibration.core.model.model import Joint as Joint
    from poe_calibration.core.model.model import Measurement as Measurement
    from poe_calibration.core.model.model import Model as Model
    from poe_calibration.core.model.model import Target as Target
    from poe_calibration.core.model.model import identifiable_dimension as identifiable_dimension
    from poe_calibration.core.planning.poses import NextBestPose as NextBestPose
    from poe_calibration.core.planning.poses import Plan as Plan
    from poe_calibration.core.planning.poses import next_best_pose as next_best_pose
    from poe_calibration.core.planning.poses import select_poses as select_poses
    from poe_calibration.core.planning.simulate import Setup as Setup
    from poe_calibration.core.planning.simulate import monte_carlo as monte_carlo
    from poe_calibration.core.planning.simulate import simulated_samples as simulated_samples

if not TYPE_CHECKING:  # __all__ and the lazy loading: the imports above, read once
    __getattr__, __dir__, __all__ = lazy_exports(__name__)
