"""What one fit is asked to do and what it gives back: :class:`FitSpec` and :class:`Fit`.

A fit is fully specified: one method (its error basis), one weighting, one way to treat
the noise, an optional prior; the model it is given says whether a compliance term is
fitted beside the geometry (``Model.compliance``). Every automatic choice (which method,
which compliance terms, which samples) is made above it, in ``core.choice``.

The methods, each an error basis the Levenberg-Marquardt steps in (``core.fit.bases``):

- ``free``: every identifiable Adjoint error, 4r + 2t + 6 columns (section II);
- ``constrained``: the composed basis that keeps the declared relations (III.A-E);
- ``projection``: free steps projected onto the relations (the paper's section III);
- ``offsets``: the measurement and tool frames and one offset per inner joint, the
  smallest model that follows a robot whose link geometry is the nominal's;
- ``frames``: the measurement and tool frames alone (a registration).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Literal, get_args

import numpy as np
from numpy.typing import NDArray

from poe_calibration.core.measurement.noise import NOISE_FRAMES, NoiseMode
from poe_calibration.core.measurement.residuals import ResidualStats

if TYPE_CHECKING:
    from poe_calibration.core.measurement import noise as noise_model
    from poe_calibration.core.model.model import Model

Array = NDArray[np.float64]
Method = Literal["free", "constrained", "projection", "offsets", "frames"]
METHODS: tuple[Method, ...] = get_args(Method)
RELATION_METHODS: tuple[Method, ...] = ("constrained", "projection")  # use the relations
REDUCED_METHODS: tuple[Method, ...] = ("offsets", "frames")  # fewer columns than free
PAPER_METHODS: tuple[Method, ...] = ("free", "constrained", "projection")  # III.E, IV.C
Weighting = Literal["whiten", "none"]
WEIGHTINGS: tuple[Weighting, ...] = get_args(Weighting)
NOISE_FRAME_CHOICES: tuple[str, ...] = (*NOISE_FRAMES, "auto")  # auto: by likelihood
Sigma = float | tuple[float, ...] | None


@dataclass(frozen=True)
class FitSpec:
    """One fully specified fit.

    ``sigma_*``: the noise to whiten with, one number or three per axis (default: the
    model's measurement section). ``noise``: ``auto`` estimates the noise from the
    residuals by variance components, starting from those sigmas; ``fixed`` keeps them.
    ``noise_frame``: ``measurement`` or ``tool`` (``core.measurement.noise``); None takes
    the model's ``measurement.noise_frame``, else the likelier of the two for full poses
    with noise auto; ``auto`` asks for that choice explicitly. ``prior``: tolerances
    (model length unit, rad) of how far the robot may be from the nominal, the MAP fit of
    ``core.fit.prior``. ``check_scale``: refuse samples whose units or frame cannot be the
    model's (``core.measurement.sanity``)."""

    method: Method = "free"
    weighting: Weighting = "whiten"
    sigma_position: Sigma = None
    sigma_orientation: Sigma = None
    noise: NoiseMode = "auto"
    noise_frame: str | None = None
    prior: tuple[float, float] | None = None
    check_scale: bool = True
    max_iter: int = 60
    warm_start: bool = True  # constrained: start from the free solution on the relations
    xtol: float = 1e-11
    ftol: float | None = None  # default 1e-10; projection 1e-5 (solver.METHOD_FTOL)


@dataclass(frozen=True)
class Fit:
    """What one fit gives back."""

    model: Model
    method: Method
    weighting: Weighting
    samples_used: int
    parameters: int  # columns of the error basis and compliance coefficients
    rank: int  # numerical rank of the whitened Jacobian in that basis
    iterations: int
    converged: bool
    reason: str
    before: ResidualStats
    after: ResidualStats
    singular_values: Array  # of the whitened Jacobian with unit-norm columns
    constraint_violation: float
    basis_composed: bool  # constrained: False, the fit steps in the tangent basis
    cost_history: list[float] = field(default_factory=list)
    sigma_position: float = float("nan")  # the noise the residuals were whitened with
    sigma_orientation: float = float("nan")  # (RMS over axes and targets)
    noise: noise_model.Estimate | None = None  # how that noise came about
    check_targets: tuple[str, ...] = ()  # targets carried through, never measured
    rank_threshold: float = float("nan")  # singular values above it count in ``rank``
    position_only: bool = False  # fitted to target positions (3 rows a sample)
    prior: tuple[float, float] | None = None  # the MAP fit's tolerances, if any


def check_choice(name: str, value: object, allowed: tuple[str, ...]) -> None:
    """A setting's value is one of ``allowed`` (None where the setting is optional is
    checked by the caller): a :class:`ConfigError` naming the setting otherwise, before
    any work (the CLI and the node exit 2 with it)."""
    if value not in allowed:
        from poe_calibration.core.errors import ConfigError

        raise ConfigError(f"unknown {name} {value!r}; expected one of {', '.join(allowed)}")


def check_spec(spec: FitSpec) -> None:
    """Every value of ``spec`` is one the fit knows."""
    from poe_calibration.core.measurement.noise import NOISE_MODES

    for name, value, allowed in (("method", spec.method, METHODS),
                                 ("weighting", spec.weighting, WEIGHTINGS),
                                 ("noise", spec.noise, NOISE_MODES)):
        check_choice(name, value, allowed)
    if spec.noise_frame is not None:
        check_choice("noise frame", spec.noise_frame, NOISE_FRAME_CHOICES)
