"""One style for the errors every front end prints: `calibrate`, `evaluate`, `replay`,
the demo and the HTML report.

Numbers have a fixed count of significant digits (``SIGNIFICANT``), never a fixed
count of decimals, so an error in metres reads ``7.40e-06 m`` rather than ``0.0000``
and one in millimetres ``0.00740 mm``; a length always carries the model's unit, an
angle ``rad``. The same quantities go to ``--json`` under the same keys
(:func:`residuals_dict`, :func:`summary_dict`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

SIGNIFICANT = 3
# plain decimals in this range, scientific notation outside it
_PLAIN = (1e-3, 1e6)
RESIDUAL_KEYS = ("rms_position", "max_position", "rms_orientation", "max_orientation")


class Residuals(Protocol):
    """What :class:`poe_calibration.core.fit.identify.ResidualStats` holds (read-only, so
    frozen dataclasses such as :class:`poe_calibration.core.analysis.metrics.Evaluation` match)."""

    @property
    def rms_position(self) -> float: ...
    @property
    def max_position(self) -> float: ...
    @property
    def rms_orientation(self) -> float: ...
    @property
    def max_orientation(self) -> float: ...


def number(x: float, digits: int = SIGNIFICANT) -> str:
    """``x`` to ``digits`` significant digits: 259 → ``259``, 0.0074 → ``0.00740``,
    7.4e-6 → ``7.40e-06``; ``nan`` and ``inf`` as such."""
    x = float(x)
    if not math.isfinite(x):
        return str(x)
    if x == 0.0:
        return "0"
    if _PLAIN[0] <= abs(x) < _PLAIN[1]:
        decimals = max(0, digits - 1 - math.floor(math.log10(abs(x))))
        return f"{x:.{decimals}f}"
    return f"{x:.{digits - 1}e}"


def length(x: float, unit: str, digits: int = SIGNIFICANT) -> str:
    """A length with its unit (the model's: ``mm`` or ``m``)."""
    return f"{number(x, digits)} {unit}"


def angle(x: float, digits: int = SIGNIFICANT) -> str:
    """An angle in rad; ``-`` where none was measured (target positions: NaN)."""
    return "-" if math.isnan(float(x)) else f"{number(x, digits)} rad"


def residuals_dict(stats: Residuals) -> dict[str, float]:
    """The JSON form of residual statistics (model units, rad)."""
    return {key: float(getattr(stats, key)) for key in RESIDUAL_KEYS}


def error_table(rows: Mapping[str, Mapping[str, float]], units: Mapping[str, str],
                indent: str = "  ") -> str:
    """Aligned rows ``label: value unit ...``; ``units`` gives each column's unit (a
    length unit or ``rad``) and, by its keys, the columns and their order."""
    columns = list(units)
    cells = {label: [angle(values[c]) if units[c] == "rad" else length(values[c], units[c])
                     for c in columns] for label, values in rows.items()}
    heads = [c.replace("_", " ") for c in columns]
    widths = [max(len(h), *(len(cells[r][i]) for r in rows)) for i, h in enumerate(heads)]
    label_w = max(len("model"), *(len(r) for r in rows))
    lines = [indent + f"{'model':<{label_w}}  " + "  ".join(
        f"{h:>{w}}" for h, w in zip(heads, widths, strict=True))]
    for label in rows:
        lines.append(indent + f"{label:<{label_w}}  " + "  ".join(
            f"{c:>{w}}" for c, w in zip(cells[label], widths, strict=True)))
    return "\n".join(lines)


def residual_table(rows: Mapping[str, Residuals], unit: str, indent: str = "  ") -> str:
    """Residuals of models against samples, one row each (e.g. nominal, calibrated)."""
    units = {"rms_position": unit, "max_position": unit, "rms_orientation": "rad",
             "max_orientation": "rad"}
    if all(math.isnan(float(v.rms_orientation)) for v in rows.values()):
        units = {k: u for k, u in units.items() if u != "rad"}  # target positions
    return error_table({k: residuals_dict(v) for k, v in rows.items()}, units, indent)


def summary_dict(result: Any, *, output: str | None = None,
                 extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The ``--json`` of `calibrate` and `replay`: the fit and its residuals before
    (``nominal``) and after (``calibrated``), in the model's unit."""
    out: dict[str, Any] = {
        "unit": result.model.length_unit, "samples": int(result.samples_used),
        "method": result.method, "weighting": result.weighting,
        "rank": int(result.rank), "parameters": int(result.parameters),
        "iterations": int(result.iterations), "converged": bool(result.converged),
        "residuals": {"nominal": residuals_dict(result.before),
                      "calibrated": residuals_dict(result.after)},
        "fitted": getattr(result, "fitted", "") or result.method,
        "compliance": _compliance_dict(result),
        "model_choice": (result.choice.as_dict() if getattr(result, "choice", None) is not None
                         and result.choice.compared else None),
        "outliers": [{"sample": o.index + 1, "reason": o.reason}
                     for o in getattr(result, "outliers", ())],
        "duplicates": [{"sample": d.index + 1, "repeats": d.first + 1}
                       for d in getattr(result, "duplicates", ())],
        "output": output}
    return out | dict(extra or {})


def method_lines(result: Any, unit: str) -> list[str]:
    """What the calibration compared (the nested test, held-out errors) and chose."""
    choice = getattr(result, "choice", None)
    if choice is None or not choice.compared:
        return []
    out = [f"  model (auto): {choice.reason}"]
    for row in choice.rows:
        mark = "*" if row.label == choice.chosen else " "
        held = (f"held-out chi-square a row {number(row.held_out_chi2)}, mean position error "
                f"{number(row.held_out_position)} {unit}"
                if math.isfinite(row.held_out_chi2) else row.note)
        test = (f"; F = {number(row.statistic)}, p = {number(row.p_value)} against "
                f"{row.against}" if row.against and row.supported else "")
        out.append(f"   {mark} {row.label} ({row.parameters} parameters): {held}{test}")
    return out


def set_aside_lines(result: Any) -> list[str]:
    """The samples the fit left out, one line each."""
    out = [f"  left out sample {d.index + 1}: {d.reason}"
           for d in getattr(result, "duplicates", ())]
    out += [f"  set aside sample {o.index + 1}: {o.reason}"
            for o in getattr(result, "outliers", ())]
    return out


def compliance_lines(result: Any) -> list[str]:
    """The compliance decision (auto) and each coefficient with its σ."""
    out = []
    if getattr(result, "choice", None) is not None:
        from poe_calibration.core.choice.result import compliance_decision

        decision = compliance_decision(result)
        if decision["mode"] == "auto":
            out.append(f"  compliance (auto): {decision['reason']}")
        out += [f"    dropped {t.term}: {number(t.coefficient)} +- {number(t.sigma)}: {t.why}"
                for t in result.choice.dropped_terms if t.term]
        out += [f"    free play at {t.term}: {t.why}" for t in result.choice.free_play]
    comp = result.model.compliance
    if comp is not None:
        sig = comp.sigma if comp.sigma is not None else [math.nan] * comp.size
        low, high = comp.stiffness_interval()
        for name, b, s, lo, hi in zip(comp.labels(result.model.joint_names), comp.coefficients,
                                      sig, low, high, strict=True):
            text = f"    {name}: {number(b)} +- {number(s)} {comp.unit}"
            if comp.source == "masses" and b > 0:
                text += (f" (stiffness {number(1 / b)} N m/rad, 95 % interval "
                         f"{number(lo)} .. {number(hi)})")
            out.append(text)
    return out


def _compliance_dict(result: Any) -> dict[str, Any]:
    """The compliance decision and the coefficients (with σ), for --json."""
    from poe_calibration.core.choice.result import compliance_decision

    out = compliance_decision(result)
    comp = result.model.compliance
    if comp is not None:
        names = comp.labels(result.model.joint_names)
        sig = comp.sigma if comp.sigma is not None else [float("nan")] * comp.size
        out = out | {"unit": comp.unit, "coefficients": {
            n: {"value": float(b), "sigma": None if s != s else float(s)}
            for n, b, s in zip(names, comp.coefficients, sig, strict=True)}}
    return out


def four_point_table(rows: Mapping[str, Sequence[float]], unit: str,
                     indent: str = "  ") -> str:
    """The paper's four-point error, (max, mean) a row."""
    return error_table({k: {"max": float(v[0]), "mean": float(v[1])} for k, v in rows.items()},
                       {"max": unit, "mean": unit}, indent)
