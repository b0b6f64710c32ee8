"""A self-contained HTML report of a calibration: of a bag replay, or of a samples file.

``write_report(DIR, ...)`` writes ``DIR/index.html``: one page, every figure a PNG
embedded as base64 (matplotlib, Agg backend), no external files. It shows

* the fit: position and orientation residuals of every sample, nominal and calibrated;
* a held-out check, when the caller gives one (``core.analysis.holdout.hold_out``): the result in
  RESULT.yaml is identified on *all* captured samples (what the node would compute); a
  second identification without every k-th sample is scored on those left out;
* each joint's correction: axis tilt (angle between nominal and calibrated axis, deg),
  axis shift (distance between the two axis lines, model units; revolute and helical
  joints), ratio and pitch changes, and the tool frame's change (``core.analysis.compare``);
* identifiability: the singular values of the scaled, whitened Jacobian at the nominal
  model, the numerical rank against the parameter count and 4r + 2t + 6;
* the session (a replay): messages rejected by reason, dwells that gave no sample and
  why, clock jumps and the clock offset (estimated or given).

``replay --report`` and ``calibrate --report`` write it alike; a samples file has no
session, so its page has every section but the last.

The report computes nothing of its own: errors come from ``core.analysis.metrics``, the
corrections from ``core.analysis.compare`` and the held-out identification from the caller;
numbers are written by ``io.format`` (the style of the command line). The page is
``PAGE`` (a ``string.Template``), each section a small function.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import math
from pathlib import Path
from string import Template
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator
from numpy.typing import NDArray

from poe_calibration.core.analysis.compare import JointCorrection, joint_corrections, tool_change
from poe_calibration.core.analysis.holdout import HeldOut
from poe_calibration.core.analysis.metrics import sample_errors
from poe_calibration.core.choice.result import Result, compliance_decision
from poe_calibration.core.measurement.samples import Samples
from poe_calibration.core.model.model import Model, counts, identifiable_dimension
from poe_calibration.io.atomic import write_atomic
from poe_calibration.io.format import angle, length, number
from poe_calibration.session.replay import ReplayOutcome

PAGE = Template("""<!DOCTYPE html>
<html><head><meta charset='utf-8'><title>$title</title><style>$css</style></head>
<body>
<h1>$title</h1>
$sections
</body></html>
""")
_CSS = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1000px;
       color: #222; line-height: 1.4; }
h1 { font-size: 1.5em; } h2 { font-size: 1.2em; margin-top: 1.8em;
     border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.6em 0; font-size: 0.92em; }
th, td { border: 1px solid #ccc; padding: 0.25em 0.6em; text-align: right; }
th { background: #f2f2f2; } td.l, th.l { text-align: left; }
img { max-width: 100%; } .note { color: #555; font-size: 0.9em; }
.warn { color: #a40; }
"""


def _png(fig: Any) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return ("<img alt='figure' src='data:image/png;base64,"
            + base64.b64encode(buf.getvalue()).decode() + "'>")


def _table(header: list[str], rows: list[list[Any]], left: int = 1) -> str:
    head = "".join(f"<th class='{'l' if i < left else ''}'>{html.escape(h)}</th>"
                   for i, h in enumerate(header))
    body = "".join("<tr>" + "".join(f"<td class='{'l' if i < left else ''}'>"
                                    f"{html.escape(str(c))}</td>" for i, c in enumerate(row))
                   + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


# -- figures ------------------------------------------------------------------------------


def _fig_residuals(before: tuple[NDArray[np.float64], ...], after: tuple[NDArray[np.float64], ...],
                   unit: str, held: NDArray[np.bool_]) -> str:
    fig, axes = plt.subplots(2, 1, figsize=(9, 5.6), sharex=True)
    index = np.arange(len(before[0]))
    for ax, k, label in ((axes[0], 0, f"position error ({unit})"),
                         (axes[1], 1, "orientation error (rad)")):
        ax.semilogy(index, before[k], "o-", ms=3, lw=0.8, color="tab:red", label="nominal")
        ax.semilogy(index, np.maximum(after[k], 1e-12), "o-", ms=3, lw=0.8,
                    color="tab:blue", label="calibrated (all samples)")
        if held.any():
            ax.plot(index[held], before[k][held], "s", ms=6, mfc="none", color="0.4",
                    label="held out in the check below")
            ax.plot(index[held], np.maximum(after[k][held], 1e-12), "s", ms=6, mfc="none",
                    color="0.4")
        ax.set_ylabel(label)
        ax.grid(True, which="major", alpha=0.3)
    axes[0].legend(loc="center left", bbox_to_anchor=(1.01, 0.5), fontsize=8)
    axes[1].set_xlabel("captured sample")
    fig.suptitle("Residual of every captured sample", fontsize=11)
    return _png(fig)


def _fig_histogram(nominal: tuple[NDArray[np.float64], ...],
                   calibrated: tuple[NDArray[np.float64], ...], unit: str) -> str:
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for ax, k, label in ((axes[0], 0, f"position error ({unit})"),
                         (axes[1], 1, "orientation error (rad)")):
        values = np.concatenate([nominal[k], calibrated[k]])
        lo = max(float(values.min()), 1e-9)
        bins = np.logspace(math.log10(lo) - 0.1, math.log10(float(values.max())) + 0.1, 30)
        ax.hist(nominal[k], bins=bins, color="tab:red", alpha=0.7, label="nominal")
        ax.hist(calibrated[k], bins=bins, color="tab:blue", alpha=0.7,
                label="calibrated (without these samples)")
        ax.set_xscale("log")
        ax.set_xlabel(label)
        ax.set_ylabel("held-out samples")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper center")
    fig.suptitle("Errors on held-out samples", fontsize=11)
    fig.tight_layout()
    return _png(fig)


def _fig_corrections(rows: list[JointCorrection], unit: str) -> str:
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.0))
    names = [r.joint for r in rows]
    axes[0].bar(names, [r.tilt_deg for r in rows], color="tab:purple")
    axes[0].set_ylabel("axis tilt (deg)")
    axes[1].bar(names, [r.shift if r.shift is not None else 0.0 for r in rows],
                color="tab:green")
    axes[1].set_ylabel(f"axis shift ({unit})")
    for ax in axes:
        ax.grid(True, axis="y", alpha=0.3)
        ax.tick_params(axis="x", labelrotation=30)
    fig.suptitle("Correction of each joint axis (calibrated vs nominal)", fontsize=11)
    fig.tight_layout()
    return _png(fig)


def _fig_singular(sv: NDArray[np.float64], rank: int) -> str:
    fig, ax = plt.subplots(figsize=(9, 3.0))
    index = np.arange(1, len(sv) + 1)
    kept = index <= rank
    ax.semilogy(index[kept], np.maximum(sv[kept], 1e-16), "o", color="tab:blue",
                label="within the rank")
    if (~kept).any():
        ax.semilogy(index[~kept], np.maximum(sv[~kept], 1e-16), "x", color="tab:red",
                    label="below the threshold")
    if len(sv):
        ax.axhline(1e-7 * sv[0], color="k", ls="--", lw=0.8, label="rank threshold 1e-7 s1")
        ax.legend(fontsize=8)
    ax.set_xlabel("singular value index")
    ax.set_ylabel("singular value")
    ax.grid(True, alpha=0.3)
    ax.set_title("Singular values of the scaled, whitened Jacobian (nominal model)",
                 fontsize=11)
    return _png(fig)


# -- page ---------------------------------------------------------------------------------

Errors = tuple[NDArray[np.float64], NDArray[np.float64]]


def _opt(value: float | None, digits: int = 3) -> str:
    return "-" if value is None else number(value, digits)


def _residual_rows(rows: dict[str, Errors], unit: str) -> list[list[str]]:
    """RMS and max of per-sample position and orientation errors, one row a model."""
    return [[label, length(float(np.sqrt(np.mean(e[0] ** 2))), unit),
             length(float(e[0].max()), unit), angle(float(np.sqrt(np.mean(e[1] ** 2)))),
             angle(float(e[1].max()))] for label, e in rows.items()]


RESIDUAL_HEADER = ["", "RMS position", "max position", "RMS orientation", "max orientation"]


def _intro(model: Model, result: Result, outcome: ReplayOutcome | None,
           samples: Samples, source: str) -> str:
    created = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    if outcome is None:
        kind = "target positions" if samples.position_only else "tool poses"
        what = (f"Samples <code>{html.escape(source)}</code> ({len(samples)} {kind})")
    else:
        stats, info = outcome.stats, outcome.info
        what = (f"Bag <code>{html.escape(str(info.path))}</code> ({stats.joint_messages} "
                f"joint states on <code>{html.escape(outcome.joint_topic)}</code>, "
                f"{stats.pose_messages} poses on <code>{html.escape(outcome.pose_topic)}"
                f"</code>, {number(stats.bag_duration)} s)")
    return (
        f"<p class='note'>{what}. Model <code>{html.escape(model.name)}"
        f"</code>, lengths in {model.length_unit}. Method {result.method}, weighting "
        f"{result.weighting}. Written {created}.</p>")


def _summary(result: Result, outcome: ReplayOutcome | None) -> str:
    unit = result.model.length_unit
    rows = [[label, length(s.rms_position, unit), length(s.max_position, unit),
             angle(s.rms_orientation), angle(s.max_orientation)]
            for label, s in (("nominal", result.before), ("calibrated", result.after))]
    parts = ["<h2>Summary</h2>", _table(RESIDUAL_HEADER, rows),
             f"<p>{result.samples_used} samples, {result.parameters} parameters, rank "
             f"{result.rank}; {'converged' if result.converged else '<b>not converged</b>'} "
             f"({html.escape(result.reason)}) after {result.iterations} iterations.</p>"]
    if outcome is None:
        return "\n".join(parts)
    stats = outcome.stats
    if stats.time_offset_estimated:
        parts.append(f"<p>Clock offset (tracker to robot clock, added to pose stamps): "
                     f"<b>{number(stats.time_offset * 1e3, 4)} ms</b>, estimated from the two "
                     "streams' motion.</p>")
    elif stats.time_offset:
        parts.append(f"<p>Clock offset (given): {number(stats.time_offset * 1e3, 4)} ms.</p>")
    else:
        parts.append("<p class='note'>Clock offset: none applied (not estimated; "
                     "<code>--estimate-time-offset</code> estimates it).</p>")
    return "\n".join(parts)


def _held_out_section(model: Model, samples: Samples, held: HeldOut | None) -> str:
    unit = model.length_unit
    parts = ["<h2>Held-out check</h2>"]
    if held is None:
        return parts[0] + "<p class='note'>No held-out check was asked for.</p>"
    k = held.every
    parts.append(
        f"<p>RESULT.yaml is identified on all {len(samples)} captured samples. For this "
        f"check a second identification with the same options leaves out every "
        f"{k}th captured sample ({int(held.mask.sum())} samples: indices "
        f"{k - 1}, {2 * k - 1}, ...); the errors below are on those "
        "left-out samples, which that calibration never saw.</p>")
    if held.result is None:
        return "\n".join(parts) + f"<p class='warn'>No held-out check: " \
            f"{html.escape(held.note)}.</p>"
    left_out = samples.subset(held.mask)
    nominal_err = sample_errors(model, left_out)
    cal_err = sample_errors(held.result.model, left_out)
    parts.append(_fig_histogram(nominal_err, cal_err, unit))
    parts.append(_table(["held-out samples", *RESIDUAL_HEADER[1:]], _residual_rows(
        {"nominal": nominal_err, "calibrated without them": cal_err}, unit)))
    return "\n".join(parts)


def _compliance_section(result: Result, theta: NDArray[np.float64]) -> str:
    """What was decided about the joint-compliance term and, when kept, each joint's
    deflection over the captured samples (``core.model.compliance``)."""
    comp = result.model.compliance
    decision = compliance_decision(result)
    text = f"{decision['mode']}: " + str(decision.get("reason") or (
        "the term was fitted" if comp is not None else "geometric model only"))
    parts = ["<h2>Joint compliance under gravity</h2>", f"<p>{html.escape(text)}</p>"]
    if comp is None:
        return "\n".join(parts)
    names = result.model.joint_names
    sigma = comp.sigma if comp.sigma is not None else np.full(comp.size, np.nan)
    rows = "".join(f"<tr><td>{html.escape(label)}</td><td>{number(b)}</td><td>{number(s)}"
                   f"</td><td>{html.escape(comp.unit)}</td></tr>"
                   for label, b, s in zip(comp.labels(names), comp.coefficients, sigma,
                                          strict=True))
    parts.append("<table><tr><th>term</th><th>coefficient</th><th>sigma</th><th>unit</th>"
                 f"</tr>{rows}</table>")
    deflection = comp.deflection(theta)
    joints = sorted(set(comp.joints.tolist()))
    fig, ax = plt.subplots(figsize=(9, 3.2))
    for j in joints:
        ax.plot(np.arange(len(theta)), deflection[:, j] * 1e3, "o-", ms=3, lw=0.8,
                label=names[j])
    ax.set_xlabel("captured sample")
    ax.set_ylabel("deflection (mrad)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.suptitle("Joint deflection under gravity at each captured sample", fontsize=11)
    parts.append(_png(fig))
    return "\n".join(parts)


def _corrections(model: Model, result: Result) -> str:
    unit = model.length_unit
    rows = joint_corrections(model, result.model)
    tool_shift, tool_angle = tool_change(model, result.model)
    return "\n".join([
        "<h2>Joint corrections</h2>",
        "<p class='note'>Tilt: angle between the nominal and the calibrated joint axis. "
        "Shift: distance between the two axis lines (revolute and helical joints; a "
        "prismatic joint's axis is a direction only). Ratio: reduction ratio (motion = "
        "ratio x reported coordinate). Pitch: screw pitch of a helical joint (length per "
        "radian). All in the measurement frame.</p>",
        _table(["joint", "type", "axis tilt (deg)", f"axis shift ({unit})", "ratio (nominal)",
                "ratio change", f"pitch change ({unit}/rad)"],
               [[r.joint, r.type, _opt(r.tilt_deg), _opt(r.shift), _opt(r.ratio_nominal, 6),
                 _opt(r.ratio_change), _opt(r.pitch_change)] for r in rows], left=2),
        f"<p>Tool frame: moved by {length(tool_shift, unit)}, rotated by "
        f"{number(tool_angle)} deg.</p>",
        _fig_corrections(rows, unit)])


def _identifiability(model: Model, result: Result) -> str:
    r, t = counts(model)
    dim, base = identifiable_dimension(model), 4 * r + 2 * t + 6
    full = (" (full)." if result.rank == result.parameters
            else " <span class='warn'>(rank-deficient)</span>.")
    return "\n".join([
        "<h2>Identifiability</h2>",
        f"<p>{r} revolute-like and {t} prismatic joints: 4r + 2t + 6 = {base}"
        + (f", plus {dim - base} calibrated ratios and pitches = {dim}" if dim > base else "")
        + f". The {result.method} method's basis has {result.parameters} parameters; the "
        f"Jacobian's numerical rank is <b>{result.rank}</b>{full}</p>",
        _fig_singular(np.asarray(result.singular_values), result.rank)])


def _session(outcome: ReplayOutcome) -> str:
    stats, cfg, info = outcome.stats, outcome.config, outcome.info
    parts = [
        "<h2>Samples and rejections</h2>",
        f"<p>{stats.captured} samples captured at {stats.dwells} dwells (stretches where "
        f"every joint stayed within joint_still_tol for a window). Session settings: "
        f"window {number(cfg.window)} s, joint_still_tol {number(cfg.joint_still_tol)}, "
        f"pose_still_tol_position {length(cfg.pose_still_tol_position, 'm')}, "
        f"pose_still_tol_orientation {angle(cfg.pose_still_tol_orientation)}, "
        f"max_time_offset {number(cfg.max_time_offset)} s.</p>"]
    rejected = [[reason, count] for reason, count in stats.rejected.items() if count]
    parts.append(("<p>Messages rejected by the session:</p>" + _table(["reason", "messages"],
                                                                      rejected))
                 if rejected else "<p>No message was rejected by the session.</p>")
    if stats.time_jumps:
        parts.append(f"<p class='warn'>{stats.time_jumps} clock jump(s) back: the session's "
                     "stream buffers were cleared.</p>")
    if stats.missed_dwells:
        t0 = info.start_ns * 1e-9
        parts.append(f"<p class='warn'>{len(stats.missed_dwells)} dwell(s) gave no sample "
                     "(not still, or the streams did not cover a common window):</p>")
        parts.append(_table(["start (s into bag)", "length (s)", "reason"],
                            [[f"{m.start - t0:.2f}", f"{m.end - m.start:.2f}", m.reason]
                             for m in stats.missed_dwells[:200]], left=0))
    else:
        parts.append("<p>Every dwell gave a sample.</p>")
    return "\n".join(parts)


def write_report(directory: str | Path, model: Model, result: Result,
                 outcome: ReplayOutcome | None, *, held_out: HeldOut | None = None,
                 title: str = "", samples: Samples | None = None, source: str = "") -> Path:
    """Write ``directory/index.html`` (created if needed); returns its path.

    Args:
        directory: output folder.
        model: the nominal model (as the fit started from it).
        result: the identification on all captured samples.
        outcome: the replay that captured them; None for a samples file.
        held_out: the held-out check to show (``core.analysis.holdout.hold_out``), if any.
        title: page title (default: model and bag or samples file names).
        samples: the samples, without a replay (default: the replay's).
        source: the samples file's name, without a replay.
    """
    if samples is None:
        if outcome is None:
            raise ValueError("write_report needs the replay outcome or the samples")
        samples = outcome.samples
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    mask = held_out.mask if held_out is not None else np.zeros(len(samples), dtype=bool)
    sections = [
        _intro(model, result, outcome, samples, source), _summary(result, outcome),
        "<h2>Residuals per sample</h2>",
        _fig_residuals(sample_errors(model, samples), sample_errors(result.model, samples),
                       model.length_unit, mask),
        _held_out_section(model, samples, held_out), _corrections(model, result),
        _compliance_section(result, samples.theta), _identifiability(model, result)]
    if outcome is not None:
        sections.append(_session(outcome))
    origin = outcome.info.path.name if outcome is not None else Path(source).name
    page_title = title or f"Calibration of {model.name} from {origin}"
    page = out / "index.html"
    write_atomic(page, PAGE.substitute(title=html.escape(page_title), css=_CSS,
                                       sections="\n".join(sections)))
    return page
