"""The calibration maths, pure numpy/scipy: models, kinematics, the fit, its analyses.

What users import from here (``from poe_calibration.core import Model, identify``) is
the ``if TYPE_CHECKING:`` block of imports below, which is also ``__all__``; each name
loads its module on first use. The rest of each subpackage is internal. Two modules
by name: one fully specified fit is ``poe_calibration.core.fit.fit.fit`` (a package
attribute ``fit`` would clash with the subpackage), and the SE(3) helpers are
``poe_calibration.core.spatial.se3`` (exp, log, Adjoint, ... of eqs. (1)-(5)).

The subpackages, from the ground up (each imports only those before it):
``spatial`` (SE(3) maths), ``model`` (the POE model, its kinematics, the compliance
term, joint relations, DH tables), ``measurement`` (samples, their noise, checks,
duplicates, closed-form frames), ``fit`` (one fully specified fit: Jacobian, error
bases, Levenberg-Marquardt), ``choice`` (the calibration: every automatic choice around
the fits), ``analysis`` (identifiability, uncertainty, metrics) and ``planning`` (pose
planning, driving, the paper's simulations). Beside them: ``errors`` (the error
hierarchy, re-exported by :mod:`poe_calibration.errors`), ``blas`` (the BLAS thread
limit) and ``compat`` (numpy/scipy version differences, in one place).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from poe_calibration._exports import lazy_exports

if TYPE_CHECKING:
    from poe_calibration.core.analysis.holdout import HeldOut as HeldOut
    from poe_calibration.core.analysis.holdout import hold_out as hold_out
    from poe_calibration.core.analysis.identifiability import rank_of as rank_of
    from poe_calibration.core.analysis.metrics import Evaluation as Evaluation
    from poe_calibration.core.analysis.metrics import TargetErrors as TargetErrors
    from poe_calibration.core.analysis.metrics import evaluate as evaluate
    from poe_calibration.core.analysis.metrics import four_point_error as four_point_error
    from poe_calibration.core.analysis.uncertainty import Covariance as Covariance
    from poe_calibration.core.analysis.uncertainty import covariance as covariance
    from poe_calibration.core.analysis.uncertainty import predicted_accuracy as predicted_accuracy
    from poe_calibration.core.choice.diagnosis import fit_warnings as fit_warnings
    from poe_calibration.core.choice.identify import identify as identify
    from poe_calibration.core.choice.options import DEFAULTS as DEFAULTS
    from poe_calibration.core.choice.options import Options as Options
    from poe_calibration.core.choice.result import Choice as Choice
    from poe_calibration.core.choice.result import Result as Result
    from poe_calibration.core.choice.robust import Outlier as Outlier
    from poe_calibration.core.choice.robust import find_outliers as find_outliers
    from poe_calibration.core.choice.robust import robust_fit as robust_fit
    from poe_calibration.core.fit.spec import Fit as Fit
    from poe_calibration.core.fit.spec import FitSpec as FitSpec
    from poe_calibration.core.measurement.duplicates import Duplicate as Duplicate
    from poe_calibration.core.measurement.duplicates import find_duplicates as find_duplicates
    from poe_calibration.core.measurement.frames import FramesEstimate as FramesEstimate
    from poe_calibration.core.measurement.frames import apply_frames as apply_frames
    from poe_calibration.core.measurement.frames import estimate_frames as estimate_frames
    from poe_calibration.core.measurement.noise import Noise as Noise
    from poe_calibration.core.measurement.residuals import ResidualStats as ResidualStats
    from poe_calibration.core.measurement.residuals import residual_stats as residual_stats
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
