"""What a calibration gives back: the chosen fit (:class:`Result`) and how it was chosen
(:class:`Choice`, one table of candidates), with the samples it set aside."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import TYPE_CHECKING, Any

from poe_calibration.core.fit.spec import Fit

if TYPE_CHECKING:
    from poe_calibration.core.choice.robust import Outlier
    from poe_calibration.core.measurement.duplicates import Duplicate
    from poe_calibration.core.measurement.frames import FramesEstimate


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True)
class Row:
    """One candidate of the table: its fit on every sample, its held-out errors over
    the folds, and the nested test against the smaller candidates inside it."""

    label: str
    parameters: int  # numerical rank of its fit on every sample
    chi2: float  # whitened with the table's noise, every sample
    held_out_chi2: float = math.nan  # mean χ² a row over the folds' held-out samples
    held_out_position: float = math.nan  # mean |δp| there, model length unit
    statistic: float = math.nan  # F against the nested candidate it is tested on
    p_value: float = math.nan
    against: str = ""  # that candidate
    supported: bool = True  # no nested candidate explains the samples as well
    note: str = ""

    def as_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"fit": self.label, "parameters": self.parameters,
                               "chi2": _num(self.chi2),
                               "held_out_chi2_per_row": _num(self.held_out_chi2),
                               "held_out_mean_position_error": _num(self.held_out_position),
                               "supported": self.supported}
        if self.against:
            out["test"] = {"kind": "F", "against": self.against,
                           "statistic": _num(self.statistic), "p_value": _num(self.p_value)}
        if self.note:
            out["note"] = self.note
        return out


@dataclass(frozen=True)
class TermNote:
    """A compliance coefficient the choice dropped, or a joint's fitted stiffness so soft
    that it is free play (backlash) taken up by gravity, not elastic compliance."""

    term: str
    coefficient: float
    sigma: float
    why: str

    def as_dict(self) -> dict[str, Any]:
        return {k: (_num(v) if isinstance(v, float) else v) for k, v in asdict(self).items()}


@dataclass(frozen=True)
class Choice:
    """How the fit was chosen: the table of candidates (in the order fitted), the one
    kept and why; the compliance terms dropped as insignificant or unphysical, and free
    play found. A single fully specified fit has an empty table."""

    chosen: str
    reason: str
    rows: tuple[Row, ...] = ()
    folds: int = 0
    level: float = 0.01
    compliance_mode: str = "off"
    dropped_terms: tuple[TermNote, ...] = ()
    free_play: tuple[TermNote, ...] = ()

    @property
    def compared(self) -> bool:
        return len(self.rows) > 1

    def as_dict(self) -> dict[str, Any]:
        return {"chosen": self.chosen, "reason": self.reason, "folds": self.folds,
                "level": self.level, "candidates": [r.as_dict() for r in self.rows]}


@dataclass(frozen=True)
class Result(Fit):
    """The calibration: the chosen fit on the samples kept, and what was decided on the
    way. ``fitted`` names the model as the table does (e.g. ``prior 3 mm, 3 mrad``);
    ``outliers`` and ``duplicates`` index the samples as given."""

    fitted: str = ""
    choice: Choice | None = None
    outliers: tuple[Outlier, ...] = ()
    duplicates: tuple[Duplicate, ...] = ()
    frames: FramesEstimate | None = None
    samples_given: int = 0
    warnings: tuple[str, ...] = ()  # what the user should hear (``core.choice.diagnosis``)

    @staticmethod
    def of(fit: Fit, **extra: Any) -> Result:
        """The result of ``fit`` with the decisions in ``extra``."""
        return Result(**{f.name: getattr(fit, f.name) for f in fields(Fit)}, **extra)


COMPLIANCE = " + compliance"  # a candidate's label suffix: it carries the compliance terms


def compliance_decision(result: Fit) -> dict[str, Any]:
    """What was decided about the compliance terms, for RESULT.yaml, ``--json`` and the
    node: the mode, whether terms were kept, which were dropped and why, free play, and
    one sentence (``reason``). The terms themselves are the model's ``compliance``."""
    choice: Choice | None = getattr(result, "choice", None)
    comp = result.model.compliance
    names = comp.labels(result.model.joint_names) if comp is not None else []
    kept = bool(names)
    mode = choice.compliance_mode if choice is not None else ("on" if kept else "off")
    out: dict[str, Any] = {"mode": mode, "kept": kept, "terms": names}
    if choice is None:
        return out
    out["reason"] = _compliance_reason(choice, kept)
    if choice.dropped_terms:
        out["dropped"] = [t.as_dict() for t in choice.dropped_terms]
    if choice.free_play:
        out["free_play"] = [t.as_dict() for t in choice.free_play]
    return out


def _compliance_reason(choice: Choice, kept: bool) -> str:
    """One sentence: why the terms were kept or not."""
    if choice.compliance_mode != "auto":
        return f"compliance {choice.compliance_mode}: {'fitted' if kept else 'not fitted'}"
    rows = {r.label: r for r in choice.rows}
    with_terms = [r for r in choice.rows if r.label.endswith(COMPLIANCE)]
    if kept:
        row = rows.get(choice.chosen)
        test = (f"F = {row.statistic:.4g}, p = {row.p_value:.3g} against {row.against}"
                if row is not None and row.against else "")
        twin = rows.get(choice.chosen.removesuffix(COMPLIANCE))
        held = ""
        if row is not None and twin is not None and twin.held_out_chi2 == twin.held_out_chi2:
            held = (f"; held-out chi-square a row {twin.held_out_chi2:.4g} -> "
                    f"{row.held_out_chi2:.4g}")
        return f"kept: {test}{held}" if test or held else "kept"
    if not with_terms:
        why = "; ".join(t.why for t in choice.dropped_terms[-1:]) or "no candidate term"
        if choice.dropped_terms and choice.dropped_terms[0].term:
            return ("not kept: every term dropped (the last "
                    f"{choice.dropped_terms[-1].term}: {why})")
        return f"not kept: {why}"
    # the chosen fit's twin with the terms, else the first fit with them
    row = rows.get(choice.chosen + COMPLIANCE, with_terms[0])
    if not row.supported:
        return f"not kept: {row.label}: {row.note}"
    if row.held_out_chi2 != row.held_out_chi2:  # NaN: not checked, its own error too high
        return f"not kept: {row.label}: {row.note}"
    return (f"not kept: the held-out error is not lower with the terms (chi-square a row "
            f"{row.held_out_chi2:.4g} for {row.label}; chosen {choice.chosen})")
