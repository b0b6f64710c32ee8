"""What a user may set for a calibration, with the defaults every front end shares.

The Python call ``identify(model, samples)``, ``poe-calibrate calibrate`` and
``replay``, and the node's ``~/identify`` take their defaults from :class:`Options`
alone: a front end passes only what its user set (``Options.with_set``), so the same
samples give the same model whichever way they arrive.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace
from typing import Any, Literal, get_args

from poe_calibration.core.errors import ConfigError
from poe_calibration.core.fit.spec import (
    METHODS,
    NOISE_FRAME_CHOICES,
    WEIGHTINGS,
    FitSpec,
    Method,
    Sigma,
    Weighting,
    check_choice,
)
from poe_calibration.core.measurement import duplicates
from poe_calibration.core.measurement.noise import NOISE_MODES, NoiseMode
from poe_calibration.core.model.compliance import MODES as COMPLIANCE_MODES

MethodChoice = Literal["auto", "free", "constrained", "projection", "offsets", "frames"]
METHOD_CHOICES: tuple[MethodChoice, ...] = get_args(MethodChoice)
OutlierMode = Literal["auto", "off"]
OUTLIER_MODES: tuple[OutlierMode, ...] = get_args(OutlierMode)
Loss = Literal["linear", "huber", "cauchy"]
LOSSES: tuple[Loss, ...] = get_args(Loss)
assert set(METHOD_CHOICES) == {"auto", *METHODS}


@dataclass(frozen=True)
class Options:
    """A calibration's settings; every field's default is the default of every front end.

    ``method``: ``auto`` fits every model the data might support (``core.choice``) and
    keeps the one with the lowest held-out error among those a nested test does not
    reject; or one of ``core.fit.spec.METHODS``. ``compliance``: the joint-compliance
    term under gravity: ``auto`` offers the significant, physical terms to the same
    choice, ``on`` always fits every term, ``off`` none; None takes the model file's
    mode, else ``auto``. ``prior``: tolerances (model length unit, rad) of a MAP fit
    toward the nominal; with method auto the scale is chosen by held-out error (default
    1 mm, 1 mrad, offered where the samples are few). ``outliers``: ``auto`` sets aside
    the samples the fit cannot explain (at most ``max_rejected`` of them, else an error
    naming the likely cause), ``off`` keeps all. ``loss``: a robust loss instead
    (Huber or Cauchy by IRLS). ``duplicates``: samples repeated exactly are fitted once
    (``drop``) or refused. ``estimate_frames``: estimate the measurement<-base and tool
    frames in closed form first (AX = YB), for a nominal in the robot's base frame.
    The noise settings and checks are those of ``core.fit.spec.FitSpec`` and
    ``core.measurement.sanity``."""

    method: MethodChoice = "auto"
    compliance: str | None = None
    prior: tuple[float, float] | None = None
    outliers: OutlierMode = "auto"
    alpha: float = 0.01
    max_rejected: float = 0.05
    loss: Loss = "linear"
    duplicates: str = "drop"
    estimate_frames: bool = False
    weighting: Weighting = "whiten"
    noise: NoiseMode = "auto"
    noise_frame: str | None = None
    sigma_position: Sigma = None
    sigma_orientation: Sigma = None
    gravity: tuple[float, float, float] | None = None
    check_scale: bool = True
    check_orientation: bool = True
    allow_few_samples: bool = False

    @staticmethod
    def with_set(**given: Any) -> Options:
        """The defaults with what a front end's user set (None: not set)."""
        return replace(Options(), **{k: v for k, v in given.items() if v is not None})

    def compliance_mode(self, model_mode: str | None) -> str:
        """The compliance mode: the option's, else the model file's, else auto."""
        return self.compliance or model_mode or "auto"

    def spec(self, method: Method, prior: tuple[float, float] | None = None, **more: Any
             ) -> FitSpec:
        """The fit of one candidate: ``method`` (and ``prior``) with these settings."""
        return FitSpec(method=method, weighting=self.weighting,
                       sigma_position=self.sigma_position,
                       sigma_orientation=self.sigma_orientation, noise=self.noise,
                       noise_frame=self.noise_frame, prior=prior,
                       check_scale=self.check_scale, **more)

    def check(self) -> None:
        """Every value is one the calibration knows: a :class:`ConfigError` naming the
        option otherwise, before any work."""
        for name, allowed in (("method", METHOD_CHOICES), ("weighting", WEIGHTINGS),
                              ("noise", NOISE_MODES), ("outliers", OUTLIER_MODES),
                              ("loss", LOSSES), ("duplicates", duplicates.MODES)):
            check_choice(name, getattr(self, name), allowed)
        if self.compliance is not None:
            check_choice("compliance", self.compliance, COMPLIANCE_MODES)
        if self.noise_frame is not None:
            check_choice("noise frame", self.noise_frame, NOISE_FRAME_CHOICES)
        if not 0 < self.alpha < 1:
            raise ConfigError(f"alpha {self.alpha!r}: expected a probability in (0, 1)")
        if not 0 <= self.max_rejected < 1:
            raise ConfigError(f"max_rejected {self.max_rejected!r}: expected a fraction in "
                              "[0, 1)")
        if self.gravity is not None:
            from poe_calibration.core.model.compliance import unit_gravity

            unit_gravity(self.gravity)


DEFAULTS = Options()
OPTION_NAMES: tuple[str, ...] = tuple(f.name for f in fields(Options))
