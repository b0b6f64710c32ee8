"""``poe-calibrate replay BAG MODEL.yaml``: calibrate from a recorded rosbag2 bag.

The bag's joint states and tool poses are streamed, in time order, through the same
calibration session the live node uses (:mod:`poe_calibration.session.replay`); the captured
samples are calibrated (:func:`poe_calibration.core.choice.identify.identify`) and the result
is written in the model file's units. Errors in the bag (missing topic, wrong type,
missing joint, truncated or corrupt file) end the program with exit code 2.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, TextIO

from poe_calibration.cli.common import (
    add_fit_arguments,
    fit_options,
    load_model_argument,
    report_warnings,
)
from poe_calibration.cli.main import COMMANDS
from poe_calibration.cli.progress import Progress
from poe_calibration.core.choice.identify import identify
from poe_calibration.core.fit.solver import poorly_excited
from poe_calibration.core.model.model import identifiable_dimension
from poe_calibration.errors import ConfigError, InsufficientDataError
from poe_calibration.io.bags import DEFAULT_JOINT_TOPIC, DEFAULT_POSE_TOPIC, replay_bag
from poe_calibration.io.result import replay_section, save_result
from poe_calibration.io.samples_csv import write_points_csv, write_samples_csv
from poe_calibration.session import SessionConfig
from poe_calibration.session.replay import ReplayOutcome

_STILLNESS = (
    ("window", "S", "stillness window: a sample averages the last S seconds"),
    ("joint_still_tol", "RAD", "largest joint spread over the window, rad or m"),
    ("pose_still_tol_position", "M",
     "largest tool position spread over the window, m (default: from the model's "
     "sigma_position, about 10 sigma; see SessionConfig.for_model)"),
    ("pose_still_tol_orientation", "RAD",
     "largest tool orientation spread over the window, rad (default: from the model's "
     "sigma_orientation, about 10 sigma)"),
    ("max_time_offset", "S", "how far apart joint and pose data may be in a window"),
    ("max_gap", "S", "longest hole between messages of one stream in a window"),
    ("eval_period", "S", "stillness is evaluated at most once per S of stream time"),
)


def add_parser(subparsers: Any) -> None:
    """Register the ``replay`` command."""
    parser = subparsers.add_parser(
        "replay", help=COMMANDS["replay"],
        description=__doc__.splitlines()[0])
    parser.add_argument("bag", type=Path, help="rosbag2 folder (with metadata.yaml) or .mcap")
    parser.add_argument("model", type=Path, help="nominal MODEL.yaml")
    parser.add_argument("--joint-topic", default=DEFAULT_JOINT_TOPIC,
                        help=f"sensor_msgs/msg/JointState topic (default {DEFAULT_JOINT_TOPIC})")
    parser.add_argument("--pose-topic", default=DEFAULT_POSE_TOPIC,
                        help="tracker topic: geometry_msgs/msg/PoseStamped, or PointStamped "
                             "of the model's targets (named by frame_id) (default "
                             f"{DEFAULT_POSE_TOPIC})")
    parser.add_argument("--point-target", metavar="NAME",
                        help="points: the target of points whose frame_id names none")
    add_fit_arguments(parser)
    parser.add_argument("--output", type=Path, help="write RESULT.yaml here")
    parser.add_argument("--samples-out", type=Path, help="write the captured samples CSV here")
    parser.add_argument("--report", type=Path, metavar="DIR",
                        help="write an HTML report (DIR/index.html)")
    parser.add_argument("--json", action="store_true",
                        help="print the fit and its residuals as JSON on stdout (the keys of "
                             "calibrate --json, plus the replay); the text goes to stderr")
    clock = parser.add_mutually_exclusive_group()
    clock.add_argument("--estimate-time-offset", action="store_true",
                       help="estimate a constant tracker-vs-robot clock offset and apply it")
    clock.add_argument("--time-offset", type=float, metavar="S",
                       help="seconds added to pose stamps (tracker clock to robot clock)")
    parser.add_argument("--max-offset-search", type=float, default=0.5, metavar="S",
                        help="largest |offset| searched by --estimate-time-offset (default 0.5)")
    still = parser.add_argument_group("stillness and matching (SI units)")
    for name, metavar, text in _STILLNESS:
        if "default" not in text:  # the session's own default, stated once
            text += f" (default {SessionConfig.__dataclass_fields__[name].default:g})"
        still.add_argument(f"--{name.replace('_', '-')}", dest=name, type=float,
                           metavar=metavar, help=text)
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    """Replay, identify, write; returns the exit code."""
    model = load_model_argument(args.model)
    targets = [t.name for t in model.targets]
    if args.point_target is not None and args.point_target not in targets:
        raise ConfigError(f"--point-target {args.point_target!r} is not a target of the "
                          f"model ({', '.join(targets) or 'it has none'})")
    config = SessionConfig.for_model(model, **{name: getattr(args, name)
                                          for name, _, _ in _STILLNESS})
    bar = Progress(f"replay {args.bag.name}", unit=" msgs")  # drawn on a terminal only
    try:
        outcome = replay_bag(args.bag, model, joint_topic=args.joint_topic,
                             pose_topic=args.pose_topic, config=config,
                             time_offset=args.time_offset,
                             estimate_offset=args.estimate_time_offset,
                             max_offset=args.max_offset_search, progress=bar,
                             point_target=args.point_target)
    finally:
        bar.close()
    text = sys.stderr if args.json else sys.stdout
    _print_replay(outcome, text)
    samples = outcome.samples
    if not len(samples):
        raise InsufficientDataError(f"no sample captured from {outcome.info.path}: "
                                    f"{_no_sample_reason(outcome)}", needed=1, have=0)
    if args.samples_out and samples.position_only:
        write_points_csv(args.samples_out, samples, model.length_unit,
                         [t.name for t in model.targets])
        print(f"wrote {args.samples_out} ({len(samples)} samples)", file=text)
    elif args.samples_out:
        write_samples_csv(args.samples_out, samples, model.length_unit)
        print(f"wrote {args.samples_out} ({len(samples)} samples)", file=text)
    weak = poorly_excited(samples, model)
    if weak:
        print(f"warning: poorly excited joints: {', '.join(weak)}", file=sys.stderr)
    options = fit_options(args)
    result = identify(model, samples, options)
    _print_result(result, model, text)
    warnings = list(result.warnings)
    report_warnings(warnings, "replay")
    if args.output:
        save_result(args.output, result, source=str(args.bag),
                    extra={"replay": replay_section(outcome), "warnings": warnings},
                    nominal=model)
        print(f"wrote {args.output}", file=text)
    if args.report:
        from poe_calibration.core.analysis.holdout import hold_out
        from poe_calibration.io.report import write_report  # matplotlib only when asked

        page = write_report(args.report, model, result, outcome,
                            held_out=hold_out(model, samples, options))
        print(f"wrote {page}", file=text)
    if args.json:
        from poe_calibration.cli.common import write_json
        from poe_calibration.io.format import summary_dict

        write_json(summary_dict(result, output=str(args.output) if args.output else None,
                                extra={"replay": replay_section(outcome),
                                       "warnings": warnings}), None)
    return 0


def _no_sample_reason(outcome: ReplayOutcome) -> str:
    stats = outcome.stats
    if not outcome.session.status().joint_states:
        return f"no usable joint-state message on {outcome.joint_topic}"
    if not outcome.session.status().poses:
        return f"no usable pose message on {outcome.pose_topic}"
    if stats.missed_dwells:
        return (f"{len(stats.missed_dwells)} dwell(s) seen, none captured; first: "
                f"{stats.missed_dwells[0].reason}; see the stillness options")
    return "the robot never stood still for a window (see --window and the tolerances)"


def _print_replay(outcome: ReplayOutcome, text: TextIO) -> None:
    stats, info = outcome.stats, outcome.info
    rate = stats.messages / stats.elapsed if stats.elapsed > 0 else float("nan")
    print(f"bag {info.path}: {stats.joint_messages} joint states ({outcome.joint_topic}), "
          f"{stats.pose_messages} poses ({outcome.pose_topic}), {stats.bag_duration:.1f} s; "
          f"replayed in {stats.elapsed:.2f} s ({rate / 1e3:.1f}k msg/s)", file=text)
    rejected = ", ".join(f"{k} {v}" for k, v in stats.rejected.items() if v) or "none"
    print(f"session: {stats.captured} samples from {stats.dwells} dwells; "
          f"dwells without a sample: {len(stats.missed_dwells)}; rejected messages: "
          f"{rejected}" + (f"; clock jumps: {stats.time_jumps}" if stats.time_jumps else ""),
          file=text)
    for miss in stats.missed_dwells[:5]:
        print(f"  no sample at t={miss.start - info.start_ns * 1e-9:.2f} s: {miss.reason}",
              file=text)
    if stats.time_offset_estimated:
        print(f"clock offset: {stats.time_offset * 1e3:+.2f} ms estimated "
              "(added to pose stamps)", file=text)
    elif stats.time_offset:
        print(f"clock offset: {stats.time_offset * 1e3:+.2f} ms given", file=text)


def _print_result(result: Any, model: Any, text: TextIO) -> None:
    from poe_calibration.io.format import (
        compliance_lines,
        method_lines,
        residual_table,
        set_aside_lines,
    )

    print(f"identify ({result.fitted or result.method}, {result.weighting}): "
          f"{result.samples_used} samples, "
          f"{result.parameters} parameters, rank {result.rank} "
          f"(4r+2t+6 and ratios/pitches: {identifiable_dimension(model)}), "
          f"{'converged' if result.converged else 'NOT converged'} ({result.reason}) "
          f"after {result.iterations} iterations", file=text)
    print("  residuals on the captured samples:", file=text)
    print(residual_table({"nominal": result.before, "calibrated": result.after},
                         model.length_unit, indent="    "), file=text)
    for line in (method_lines(result, model.length_unit) + compliance_lines(result)
                 + set_aside_lines(result)):
        print(line, file=text)
