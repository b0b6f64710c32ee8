"""A self-contained HTML report of a bag replay and its calibration.

``write_report(DIR, ...)`` writes ``DIR/index.html``: one page, every figure a PNG
embedded as base64 (matplotlib, Agg backend), no external files. It shows

* the fit: position and orientation residuals of every sample, nominal and calibrated;
* a held-out check: the result in RESULT.yaml is identified on *all* captured samples
  (what the node would compute); for the report a second identification, with the same
  options, leaves out every 5th captured sample (indices 4, 9, 14, ...) and the
  histogram shows the nominal and that calibration's errors on the left-out samples;
* each joint's correction: axis tilt (angle between nominal and calibrated axis, deg),
  axis shift (distance between the two axis lines, model units; revolute and helical
  joints), ratio and pitch changes, and the tool frame's change;
* identifiability: the singular values of the scaled, whitened Jacobian at the nominal
  model, the numerical rank against the parameter count and 4r + 2t + 6;
* the session: messages rejected by reason, dwells that gave no sample and why, clock
  jumps and the clock offset (estimated or given).
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import math
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import MaxNLocator
from numpy.typing import NDArray

from poe_calibration.core.identify import Options, Result, identify
from poe_calibration.core.kinematics import Chain
from poe_calibration.core.model import Model, counts, identifiable_dimension
from poe_calibration.core.samples import Samples
from poe_calibration.errors import PoeCalibrationError
from poe_calibration.session.replay import ReplayOutcome

HOLD_OUT_EVERY = 5  # every 5th captured sample is held out for the report's check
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


def _residuals(model_or_chain: Model | Chain,
               samples: Samples) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-sample position (model units) and orientation (rad) errors."""
    chain = (model_or_chain if isinstance(model_or_chain, Chain)
             else Chain.from_model(model_or_chain))
    g = chain.forward(samples.theta)
    dp = np.linalg.norm(samples.poses[:, :3, 3] - g[:, :3, 3], axis=1)
    rel = np.einsum("mji,mjk->mik", g[:, :3, :3], samples.poses[:, :3, :3])
    angle = np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1) / 2, -1, 1))
    return dp, angle


def _table(header: list[str], rows: list[list[Any]], left: int = 1) -> str:
    head = "".join(f"<th class='{'l' if i < left else ''}'>{html.escape(h)}</th>"
                   for i, h in enumerate(header))
    body = "".join("<tr>" + "".join(f"<td class='{'l' if i < left else ''}'>"
                                    f"{html.escape(str(c))}</td>" for i, c in enumerate(row))
                   + "</tr>" for row in rows)
    return f"<table><tr>{head}</tr>{body}</table>"


# -- joint corrections --------------------------------------------------------------------


def _axis_line(twist: NDArray[np.float64], prismatic: bool) -> tuple[NDArray[np.float64],
                                                                    NDArray[np.float64] | None]:
    """(unit direction, point on the axis or None for a prismatic joint)."""
    if prismatic:
        v = twist[:3]
        return v / np.linalg.norm(v), None
    w = twist[3:]
    w = w / np.linalg.norm(w)
    return w, np.cross(w, twist[:3])  # the axis point nearest the origin (pitch drops out)


def _line_distance(p1: NDArray[np.float64], d1: NDArray[np.float64], p2: NDArray[np.float64],
                   d2: NDArray[np.float64]) -> float:
    cross = np.cross(d1, d2)
    norm = float(np.linalg.norm(cross))
    if norm < 1e-9:
        return float(np.linalg.norm(np.cross(p2 - p1, d1)))
    return abs(float((p2 - p1) @ cross)) / norm


def joint_corrections(nominal: Model, calibrated: Model) -> list[dict[str, Any]]:
    """Per joint: axis tilt (deg), axis shift (model units), ratio and pitch changes."""
    rows = []
    for a, b in zip(nominal.joints, calibrated.joints, strict=True):
        prismatic = a.type == "prismatic"
        da, pa = _axis_line(np.asarray(a.twist, dtype=float), prismatic)
        db, pb = _axis_line(np.asarray(b.twist, dtype=float), prismatic)
        tilt = math.degrees(math.acos(min(1.0, abs(float(da @ db)))))
        shift = None if pa is None or pb is None else _line_distance(pa, da, pb, db)
        rows.append({"joint": a.name, "type": a.type, "tilt_deg": tilt, "shift": shift,
                     "ratio_nominal": a.ratio, "ratio_change": b.ratio - a.ratio,
                     "pitch_change": (b.pitch - a.pitch) if a.type == "helical" else None})
    return rows


def _tool_change(nominal: Model, calibrated: Model) -> tuple[float, float]:
    ta, tb = np.asarray(nominal.tool), np.asarray(calibrated.tool)
    shift = float(np.linalg.norm(tb[:3, 3] - ta[:3, 3]))
    rel = ta[:3, :3].T @ tb[:3, :3]
    angle = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(rel) - 1) / 2))))
    return shift, angle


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


def _fig_corrections(rows: list[dict[str, Any]], unit: str) -> str:
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.0))
    names = [r["joint"] for r in rows]
    axes[0].bar(names, [r["tilt_deg"] for r in rows], color="tab:purple")
    axes[0].set_ylabel("axis tilt (deg)")
    axes[1].bar(names, [r["shift"] if r["shift"] is not None else 0.0 for r in rows],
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


def _fmt(value: float | None, digits: int = 4) -> str:
    if value is None:
        return "-"
    return f"{value:.{digits}g}"


def _held_out(model: Model, samples: Samples,
              options: Options) -> tuple[NDArray[np.bool_], Result | None, str]:
    held = np.arange(len(samples)) % HOLD_OUT_EVERY == HOLD_OUT_EVERY - 1
    if not held.any():
        return held, None, "too few samples to hold any out"
    try:
        return held, identify(model, samples.subset(~held), options), ""
    except PoeCalibrationError as exc:
        return held, None, f"the identification without the held-out samples failed: {exc}"


def write_report(directory: str | Path, model: Model, result: Result,
                 outcome: ReplayOutcome, *, options: Options | None = None,
                 title: str = "") -> Path:
    """Write ``directory/index.html`` (created if needed); returns its path.

    Args:
        directory: output folder.
        model: the nominal model.
        result: the identification on all captured samples.
        outcome: the replay that captured them.
        options: the identification options (for the held-out check).
        title: page title (default: model and bag names).
    """
    opts = options or Options(method=result.method, weighting=result.weighting)
    samples, stats, info = outcome.samples, outcome.stats, outcome.info
    unit = model.length_unit
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    before = _residuals(model, samples)
    after = _residuals(result.model, samples)
    held, held_result, held_note = _held_out(model, samples, opts)
    parts: list[str] = []
    page_title = title or f"Calibration of {model.name} from {info.path.name}"
    parts.append(f"<h1>{html.escape(page_title)}</h1>")
    created = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    parts.append(
        f"<p class='note'>Bag <code>{html.escape(str(info.path))}</code> "
        f"({stats.joint_messages} joint states on <code>{html.escape(outcome.joint_topic)}"
        f"</code>, {stats.pose_messages} poses on <code>{html.escape(outcome.pose_topic)}"
        f"</code>, {stats.bag_duration:.1f} s). Model <code>{html.escape(model.name)}</code>"
        f", lengths in {unit}. Method {result.method}, weighting {result.weighting}. "
        f"Written {created}.</p>")

    # summary
    parts.append("<h2>Summary</h2>")
    parts.append(_table(
        ["", f"RMS position ({unit})", f"max position ({unit})", "RMS orientation (rad)",
         "max orientation (rad)"],
        [[label, _fmt(s.rms_position), _fmt(s.max_position), _fmt(s.rms_orientation),
          _fmt(s.max_orientation)] for label, s in (("nominal", result.before),
                                                    ("calibrated", result.after))]))
    parts.append(
        f"<p>{result.samples_used} samples, {result.parameters} parameters, rank "
        f"{result.rank}; {'converged' if result.converged else '<b>not converged</b>'} "
        f"({html.escape(result.reason)}) after {result.iterations} iterations.</p>")
    if stats.time_offset_estimated:
        parts.append(f"<p>Clock offset (tracker to robot clock, added to pose stamps): "
                     f"<b>{stats.time_offset * 1e3:+.3f} ms</b>, estimated from the two "
                     "streams' motion.</p>")
    elif stats.time_offset:
        parts.append(f"<p>Clock offset (given): {stats.time_offset * 1e3:+.3f} ms.</p>")
    else:
        parts.append("<p class='note'>Clock offset: none applied (not estimated; "
                     "<code>--estimate-time-offset</code> estimates it).</p>")

    # residuals per sample
    parts.append("<h2>Residuals per sample</h2>")
    parts.append(_fig_residuals(before, after, unit, held))

    # held-out check
    parts.append("<h2>Held-out check</h2>")
    parts.append(
        f"<p>RESULT.yaml is identified on all {len(samples)} captured samples. For this "
        f"check a second identification with the same options leaves out every "
        f"{HOLD_OUT_EVERY}th captured sample ({int(held.sum())} samples: indices "
        f"{HOLD_OUT_EVERY - 1}, {2 * HOLD_OUT_EVERY - 1}, ...); the errors below are on those "
        "left-out samples, which that calibration never saw.</p>")
    if held_result is not None:
        held_samples = samples.subset(held)
        nominal_err = _residuals(model, held_samples)
        cal_err = _residuals(held_result.model, held_samples)
        parts.append(_fig_histogram(nominal_err, cal_err, unit))
        parts.append(_table(
            ["held-out samples", f"RMS position ({unit})", f"max position ({unit})",
             "RMS orientation (rad)", "max orientation (rad)"],
            [[label, _fmt(float(np.sqrt(np.mean(e[0] ** 2)))), _fmt(float(e[0].max())),
              _fmt(float(np.sqrt(np.mean(e[1] ** 2)))), _fmt(float(e[1].max()))]
             for label, e in (("nominal", nominal_err), ("calibrated without them", cal_err))]))
    else:
        parts.append(f"<p class='warn'>No held-out check: {html.escape(held_note)}.</p>")

    # joint corrections
    rows = joint_corrections(model, result.model)
    parts.append("<h2>Joint corrections</h2>")
    parts.append(
        "<p class='note'>Tilt: angle between the nominal and the calibrated joint axis. "
        "Shift: distance between the two axis lines (revolute and helical joints; a "
        "prismatic joint's axis is a direction only). Ratio: reduction ratio (motion = "
        "ratio x reported coordinate). Pitch: screw pitch of a helical joint (length per "
        "radian). All in the measurement frame.</p>")
    parts.append(_table(
        ["joint", "type", "axis tilt (deg)", f"axis shift ({unit})", "ratio (nominal)",
         "ratio change", f"pitch change ({unit}/rad)"],
        [[r["joint"], r["type"], _fmt(r["tilt_deg"]), _fmt(r["shift"]),
          _fmt(r["ratio_nominal"], 6), _fmt(r["ratio_change"]), _fmt(r["pitch_change"])]
         for r in rows], left=2))
    tool_shift, tool_angle = _tool_change(model, result.model)
    parts.append(f"<p>Tool frame: moved by {tool_shift:.4g} {unit}, rotated by "
                 f"{tool_angle:.4g} deg.</p>")
    parts.append(_fig_corrections(rows, unit))

    # identifiability
    r, t = counts(model)
    dim = identifiable_dimension(model)
    parts.append("<h2>Identifiability</h2>")
    extra = dim - (4 * r + 2 * t + 6)
    parts.append(
        f"<p>{r} revolute-like and {t} prismatic joints: 4r + 2t + 6 = {4 * r + 2 * t + 6}"
        + (f", plus {extra} calibrated ratios and pitches = {dim}" if extra else "")
        + f". The {result.method} method's basis has {result.parameters} parameters; the "
        f"Jacobian's numerical rank is <b>{result.rank}</b>"
        + (" (full)." if result.rank == result.parameters else
           " <span class='warn'>(rank-deficient)</span>.") + "</p>")
    parts.append(_fig_singular(np.asarray(result.singular_values), result.rank))

    # session
    parts.append("<h2>Samples and rejections</h2>")
    parts.append(
        f"<p>{stats.captured} samples captured at {stats.dwells} dwells (stretches where "
        f"every joint stayed within joint_still_tol for a window). Session settings: "
        f"window {outcome.config.window} s, joint_still_tol {outcome.config.joint_still_tol}"
        f", pose_still_tol_position {outcome.config.pose_still_tol_position} m, "
        f"pose_still_tol_orientation {outcome.config.pose_still_tol_orientation} rad, "
        f"max_time_offset {outcome.config.max_time_offset} s.</p>")
    rejected = [[reason, count] for reason, count in stats.rejected.items() if count]
    if rejected:
        parts.append("<p>Messages rejected by the session:</p>")
        parts.append(_table(["reason", "messages"], rejected))
    else:
        parts.append("<p>No message was rejected by the session.</p>")
    if stats.time_jumps:
        parts.append(f"<p class='warn'>{stats.time_jumps} clock jump(s) back: the session's "
                     "stream buffers were cleared.</p>")
    if stats.missed_dwells:
        parts.append(f"<p class='warn'>{len(stats.missed_dwells)} dwell(s) gave no sample "
                     "(not still, or the streams did not cover a common window):</p>")
        t0 = info.start_ns * 1e-9
        parts.append(_table(["start (s into bag)", "length (s)", "reason"],
                            [[f"{m.start - t0:.2f}", f"{m.end - m.start:.2f}", m.reason]
                             for m in stats.missed_dwells[:200]], left=0))
    else:
        parts.append("<p>Every dwell gave a sample.</p>")
    page = out / "index.html"
    page.write_text(
        "<!DOCTYPE html><html><head><meta charset='utf-8'><title>"
        + html.escape(page_title) + "</title><style>" + _CSS + "</style></head><body>"
        + "\n".join(parts) + "</body></html>\n", encoding="utf-8")
    return page
