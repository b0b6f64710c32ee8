"""The calibration maths, pure numpy/scipy: models, kinematics, the fit, its analyses.

What users import from here (``from poe_calibration.core import Model, Samples``) is
named in ``__all__``; each name loads its module on first use. The rest of each module
is internal. Two exceptions by name: the identification itself is
``poe_calibration.core.identify.identify`` (the function has its module's name, which a
package attribute cannot hold for both), and the SE(3) helpers are the module
``poe_calibration.core.se3`` (exp, log, adjoint, ... of eqs. (1)-(5)).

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
    from poe_calibration.core.diagnosis import fit_warnings
    from poe_calibration.core.frames import FramesEstimate, apply_frames, estimate_frames
    from poe_calibration.core.holdout import HeldOut, hold_out
    from poe_calibration.core.identifiability import rank_of
    from poe_calibration.core.identify import Options, ResidualStats, Result, residual_stats
    from poe_calibration.core.kinematics import Chain
    from poe_calibration.core.metrics import (
        Evaluation,
        TargetErrors,
        evaluate,
        four_point_error,
    )
    from poe_calibration.core.model import (
        Constraint,
        Joint,
        Measurement,
        Model,
        Target,
        identifiable_dimension,
    )
    from poe_calibration.core.noise import Noise
    from poe_calibration.core.planning import NextBestPose, Plan, next_best_pose, select_poses
    from poe_calibration.core.robust import Outlier, find_outliers, robust_identify
    from poe_calibration.core.samples import Samples
    from poe_calibration.core.sanity import check_samples
    from poe_calibration.core.simulate import Setup, monte_carlo, simulated_samples
    from poe_calibration.core.uncertainty import (
        Covariance,
        ModelChoice,
        compare_methods,
        covariance,
        predicted_accuracy,
    )

__all__ = [
    "Chain",
    "Constraint",
    "Covariance",
    "Evaluation",
    "FramesEstimate",
    "HeldOut",
    "Joint",
    "Measurement",
    "Model",
    "ModelChoice",
    "NextBestPose",
    "Noise",
    "Options",
    "Outlier",
    "Plan",
    "ResidualStats",
    "Result",
    "Samples",
    "Setup",
    "Target",
    "TargetErrors",
    "apply_frames",
    "check_samples",
    "compare_methods",
    "covariance",
    "estimate_frames",
    "evaluate",
    "find_outliers",
    "fit_warnings",
    "four_point_error",
    "hold_out",
    "identifiable_dimension",
    "monte_carlo",
    "next_best_pose",
    "predicted_accuracy",
    "rank_of",
    "residual_stats",
    "robust_identify",
    "select_poses",
    "simulated_samples",
]

_EXPORTS = {
    "diagnosis": ("fit_warnings",),
    "frames": ("FramesEstimate", "apply_frames", "estimate_frames"),
    "identifiability": ("rank_of",),
    "identify": ("Options", "ResidualStats", "Result", "residual_stats"),
    "kinematics": ("Chain",),
    "holdout": ("HeldOut", "hold_out"),
    "metrics": ("Evaluation", "TargetErrors", "evaluate", "four_point_error"),
    "model": ("Constraint", "Joint", "Measurement", "Model", "Target",
              "identifiable_dimension"),
    "noise": ("Noise",),
    "planning": ("NextBestPose", "Plan", "next_best_pose", "select_poses"),
    "robust": ("Outlier", "find_outliers", "robust_identify"),
    "samples": ("Samples",),
    "sanity": ("check_samples",),
    "simulate": ("Setup", "monte_carlo", "simulated_samples"),
    "uncertainty": ("Covariance", "ModelChoice", "compare_methods", "covariance",
                    "predicted_accuracy"),
}

if not TYPE_CHECKING:  # the checkers see the imports above
    __getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)
