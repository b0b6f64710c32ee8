"""Replay speed: a 100k-message bag through ``replay_bag`` vs rosbags decoding alone.

Targets: replay >= 50k messages/s and >= 0.5 x the rate at which rosbags alone
(AnyReader + ``deserialize_cdr`` of every message) decodes the same bag, measured in
the same run. The bag is simulated (test/session_bags.py, the paper's 6-DoF robot) into a
temporary folder. Besides the full replay, the table splits the cost into reading and
decoding (the replay with a session that does nothing) and the session alone (the same
messages, pre-decoded, fed to a CalibrationSession).

Run: .venv/bin/python benchmarks/replay_speed.py [--write benchmarks/REPLAY.md]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rosbags.highlevel import AnyReader  # noqa: E402

from poe_calibration.io.bags import replay_bag  # noqa: E402
from poe_calibration.io.cdr import JointStateDecoder, PoseStampedDecoder  # noqa: E402
from poe_calibration.io.model_yaml import load_model  # noqa: E402
from poe_calibration.session import CalibrationSession, SessionConfig  # noqa: E402

MESSAGES = 100_000
MIXES = {  # name: (joint Hz, pose Hz, description)
    "A": (100.0, 50.0, "joints 100 Hz, tracker 50 Hz (the bundled 6-DoF bag's rates)"),
    "B": (500.0, 100.0, "joints 500 Hz, tracker 100 Hz"),
}


def _make_bags() -> ModuleType:
    """test/session_bags.py, the simulated-session writer of the bundled bags."""
    sys.path.insert(0, str(ROOT / "test"))
    import session_bags

    return session_bags


def _median(fn: Callable[[], Any], repeats: int) -> float:
    """Median wall time of ``repeats`` runs (the machine is shared: not the best)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


class _NullSession(CalibrationSession):
    """Accepts everything and does nothing: measures reading + decoding + the loop."""

    def receive_joint_state(self, sec: int, nanosec: int, received_ns: int, names: Any,
                            positions: Any) -> str | None:
        return None

    def receive_pose(self, sec: int, nanosec: int, received_ns: int, position: Any,
                     quaternion_xyzw: Any) -> str | None:
        return None


def measure(mix: str, workdir: Path, repeats: int) -> dict[str, Any]:
    """Generate the mix's 100k-message bag and time every stage."""
    mb = _make_bags()
    joint_hz, pose_hz, _ = MIXES[mix]
    truth = load_model(ROOT / "config/paper_6dof/strict.yaml")
    nominal = load_model(ROOT / "config/paper_6dof/nominal.yaml")
    seconds = MESSAGES / (joint_hz + pose_hz)
    dwells = int(seconds / 2.0) + 1
    bag = workdir / f"bench_{mix}"
    spec = mb.SimSpec(dwells=dwells, seed=42, joint_rate=joint_hz, pose_rate=pose_hz)
    count = mb.write_bag(bag, truth, spec)

    def rosbags_decode() -> None:
        with AnyReader([bag]) as reader:
            for conn, _, raw in reader.messages(connections=reader.connections):
                reader.deserialize(raw, conn.msgtype)

    def rosbags_raw() -> None:
        with AnyReader([bag]) as reader:
            for _ in reader.messages(connections=reader.connections):
                pass

    samples: list[int] = []

    def replay() -> None:
        samples.append(len(replay_bag(bag, nominal).samples))

    def replay_null() -> None:
        replay_bag(bag, nominal, session=_NullSession(nominal.joint_names,
                                                      SessionConfig.for_model(nominal)))

    # pre-decoded plain numbers, to time the session alone
    decoded: list[tuple[bool, float, Any, Any]] = []
    dj, dp = JointStateDecoder(), PoseStampedDecoder()
    with AnyReader([bag]) as reader:
        for conn, _, raw in reader.messages(connections=reader.connections):
            if conn.topic == spec.joint_topic:
                sec, ns, names, pos = dj(raw)
                decoded.append((True, sec + ns * 1e-9, names, pos))
            else:
                sec, ns, values = dp(raw)
                decoded.append((False, sec + ns * 1e-9, values[:3], values[3:]))

    def session_only() -> None:
        sess = CalibrationSession(nominal.joint_names, SessionConfig.for_model(nominal))
        add_joint, add_pose = sess.add_joint_state, sess.add_pose
        for is_joint, stamp, a, b in decoded:
            if is_joint:
                add_joint(stamp, a, b)
            else:
                add_pose(stamp, a, b)

    times = {
        "rosbags raw iteration": _median(rosbags_raw, repeats),
        "rosbags decode (AnyReader + deserialize_cdr)": _median(rosbags_decode, repeats),
        "replay, reading + decoding only (null session)": _median(replay_null, repeats),
        "session alone (pre-decoded messages)": _median(session_only, repeats),
        "replay (replay_bag, full)": _median(replay, repeats),
    }
    return {"mix": mix, "messages": count, "dwells": dwells, "samples": samples[-1],
            "size_mb": sum(f.stat().st_size for f in bag.iterdir()) / 1e6, "times": times}


def table(results: list[dict[str, Any]]) -> str:
    """Markdown tables and the verdict for each mix."""
    lines = []
    for res in results:
        text = MIXES[res["mix"]][2]
        n = res["messages"]
        lines.append(f"### Mix {res['mix']}: {text}\n")
        lines.append(f"{n} messages ({res['dwells']} dwells, {res['size_mb']:.1f} MB, "
                     f"{res['samples']} samples captured)\n")
        lines.append("| stage | time (s) | messages/s | µs/message |")
        lines.append("|---|---:|---:|---:|")
        for stage, seconds in res["times"].items():
            lines.append(f"| {stage} | {seconds:.3f} | {n / seconds:,.0f} | "
                         f"{seconds / n * 1e6:.1f} |")
        rate = n / res["times"]["replay (replay_bag, full)"]
        ref = n / res["times"]["rosbags decode (AnyReader + deserialize_cdr)"]
        ok_abs, ok_rel = rate >= 50_000, rate >= 0.5 * ref
        lines.append("")
        lines.append(f"Replay {rate:,.0f} msg/s: target >= 50,000 msg/s "
                     f"{'met' if ok_abs else '**not met**'}; {rate / ref:.2f} x rosbags decode "
                     f"({ref:,.0f} msg/s), target >= 0.5 x {'met' if ok_rel else '**not met**'}."
                     "\n")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mix", choices=[*MIXES, "all"], default="all")
    parser.add_argument("--repeats", type=int, default=5, help="median of N runs per stage")
    parser.add_argument("--write", type=Path, help="also write the report (Markdown) here")
    args = parser.parse_args()
    mixes = list(MIXES) if args.mix == "all" else [args.mix]
    with tempfile.TemporaryDirectory(prefix="replay_bench_") as tmp:
        results = [measure(mix, Path(tmp), args.repeats) for mix in mixes]
    machine = (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
               f"Python {platform.python_version()}, {platform.system()} {platform.release()}")
    head = (f"# Bag replay speed\n\n{_dt.date.today().isoformat()}, {machine}. "
            "`benchmarks/replay_speed.py` (median of "
            f"{args.repeats} runs per stage; the machine is shared with other test "
            f"runs, load average {os.getloadavg()[0]:.1f} at the end).\n")
    text = head + "\n" + table(results)
    print(text)
    if args.write:
        args.write.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
