"""Side-by-side calibration benchmark against peer tools (make bench-peers).

Run with our venv's python. Sets up each peer's venv under .venvs/<peer> from
<peer>/requirements.txt (once; a stamp holds the requirements' hash), writes the
shared pose sets (gen_data.py), runs every adapter as a subprocess with its own
venv's python (dropping _ROS_WHEELS_BOOTSTRAP_COMPLETE and LD_LIBRARY_PATH from
the environment), collects the JSON lines into results.jsonl and RESULTS.md.
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
PEERS = ("pybotics", "robotkinecal", "figaroh")
# per tool: largest N run and a timeout per adapter process (seconds). pybotics
# takes ~220 s for one N=100 fit here (finite differences over a per-pose
# Python FK), so it is capped at N=100, seed 0, one repeat; FIGAROH (~2 s at
# N=100, finite-difference LM over a per-sample Python loop) at N=10000 (3 repeats
# where the first call is a warm-up, i.e. < 5 s: N=100 and the real set).
# The real data set (REAL) is run once (its fixed split) by every tool, caps on N
# and seeds aside.
CAPS = {
    "ours": {"max_n": 10000, "timeout": 600, "seeds": None, "repeats": 3},
    "robotkinecal": {"max_n": 10000, "timeout": 900, "seeds": None, "repeats": 3},
    "figaroh": {"max_n": 10000, "timeout": 900, "seeds": None, "repeats": 3},
    "pybotics": {"max_n": 100, "timeout": 400, "seeds": [0], "repeats": 1},
}
TOOLS = ("ours", "robotkinecal", "figaroh", "pybotics")
SYNTHETIC = ("paper_6dof", "paper_scara")
REAL = ("two_axis_positioner",)  # gen_real.py, from ../shared/datasets/ (read in place)
EQUAL_REL = 0.01  # accuracy "equal" to a peer's: within 1 % (relative)


def clean_env() -> dict[str, str]:
    env = dict(os.environ)
    for k in ("_ROS_WHEELS_BOOTSTRAP_COMPLETE", "LD_LIBRARY_PATH", "PYTHONPATH"):
        env.pop(k, None)
    return env


def python_of(tool: str) -> str:
    return sys.executable if tool == "ours" else str(HERE / ".venvs" / tool / "bin" / "python")


def setup(peer: str) -> str | None:
    """Create/refresh the peer's venv; the pip error text if it cannot be installed."""
    req = HERE / peer / "requirements.txt"
    venv = HERE / ".venvs" / peer
    digest = hashlib.sha256(req.read_bytes()).hexdigest()
    stamp = venv / ".stamp-requirements"
    if stamp.exists() and stamp.read_text() == digest:
        return None
    print(f"== setting up {venv}", flush=True)
    base = os.environ.get("PYTHON", "python3")
    subprocess.run([base, "-m", "venv", str(venv)], check=True, env=clean_env())
    r = subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q",
                        "--disable-pip-version-check", "-r", str(req)],
                       capture_output=True, text=True, env=clean_env())
    if r.returncode != 0:
        return (r.stderr or r.stdout).strip()[-2000:]
    stamp.write_text(digest)
    return None


def run_one(tool: str, data: Path, repeats: int, timeout: float) -> dict:
    cmd = [python_of(tool), str(HERE / tool / "adapter.py"), str(data), "--repeats", str(repeats)]
    load1 = os.getloadavg()[0]
    t = time.perf_counter()
    try:
        r = subprocess.run(cmd, capture_output=True, text=True, env=clean_env(),
                           timeout=timeout, cwd=HERE)
    except subprocess.TimeoutExpired:
        return {"tool": tool, "error": f"timeout after {timeout:.0f} s", "wall_s": timeout,
                "load1": load1}
    wall = time.perf_counter() - t
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        return {"tool": tool, "error": f"exit {r.returncode}: {r.stderr.strip()[-600:]}",
                "wall_s": wall, "load1": load1}
    rec = json.loads(lines[-1])
    rec["wall_s"] = wall
    rec["load1"] = load1  # 1-minute load average just before the adapter started
    rec["date"] = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return rec


def versions() -> dict[str, str]:
    out = {}
    for peer in PEERS:
        req = HERE / peer / "requirements.txt"
        pins = [ln.strip() for ln in req.read_text().splitlines()
                if ln.split("==")[0].lower() in (peer, "pin", "roboticstoolbox-python",
                                                 "numpy", "scipy", "spatialmath-python")]
        out[peer] = ", ".join(pins)
    r = subprocess.run([sys.executable, "-c", "import numpy, scipy; print(numpy.__version__,"
                        " scipy.__version__)"], capture_output=True, text=True)
    out["ours"] = "poe_calibration (this tree), numpy/scipy " + r.stdout.strip()
    return out


def cpu_model() -> str:
    try:
        for ln in Path("/proc/cpuinfo").read_text().splitlines():
            if ln.startswith("model name"):
                return ln.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def fmt(x, spec=".4g"):
    return "—" if x is None else format(x, spec)


def _med(rs: list[dict], k: str) -> float:
    return statistics.median(r[k] for r in rs)


def _groups(records: list[dict]) -> dict:
    groups: dict = {}
    for r in records:
        groups.setdefault((r.get("robot", "?"), r.get("n", 0), r["tool"]), []).append(r)
    return groups


def _rank(k):
    return (k[0], k[1], TOOLS.index(k[2]) if k[2] in TOOLS else 9)


def _note(rs: list[dict], good: list[dict], tool: str) -> str:
    note = "; ".join(sorted({r["error"][:160] for r in rs if "error" in r}))
    extra = [r.get("workaround") for r in good if r.get("workaround")]
    if extra:
        note = "; ".join(sorted(set(extra)) + ([note] if note else []))
    if tool == "pybotics" and good:
        note = "; ".join(filter(None, ["position-only fit; iterations = residual evals", note]))
    return note


def _load_text(rs: list[dict]) -> str:
    loads = [r["load1"] for r in rs if "load1" in r]
    if not loads:
        return "not recorded"
    lo, hi = f"{min(loads):.2f}", f"{max(loads):.2f}"
    return lo if lo == hi else f"{lo}-{hi}"


def synthetic_table(records: list[dict]) -> list[str]:
    ours = {}
    for r in records:
        if r["tool"] == "ours" and "error" not in r:
            ours.setdefault((r["robot"], r["n"]), []).append(r)
    lines = ["| robot | N | tool | seeds | tool-pt err mean (mm) | tool-pt err max (mm) | "
             "pos RMS (mm) | iterations | identify (s) | process (s) | peak RSS (MB) | "
             "err ratio (mean) | identify-time ratio | load (1 min) | note |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    groups = _groups(records)
    for key in sorted(groups, key=_rank):
        rs = groups[key]
        good = [r for r in rs if "error" not in r]
        robot, n, tool = key
        note = _note(rs, good, tool)
        if not good:
            lines.append(f"| {robot} | {n} | {tool} | {len(rs)} | — | — | — | — | — | — | — | "
                         f"— | — | — | {note} |")
            continue
        ref = ours.get((robot, n))
        seeds = {r["seed"] for r in good}
        ratio_e = ratio_t = None
        if ref and tool != "ours":
            rr = [r for r in ref if r["seed"] in seeds]
            if rr:
                ratio_e = _med(good, "tool_err_mean_mm") / _med(rr, "tool_err_mean_mm")
                ratio_t = _med(good, "identify_s") / _med(rr, "identify_s")
        lines.append(
            f"| {robot} | {n} | {tool} | {len(good)}/{len(rs)} | "
            f"{fmt(_med(good, 'tool_err_mean_mm'))} | "
            f"{fmt(max(r['tool_err_max_mm'] for r in good))} | {fmt(_med(good, 'pos_rms_mm'))} | "
            f"{fmt(_med(good, 'iterations'), '.0f')} | {fmt(_med(good, 'identify_s'))} | "
            f"{fmt(_med(good, 'wall_s'), '.3g')} | {fmt(_med(good, 'maxrss_mb'), '.0f')} | "
            f"{fmt(ratio_e, '.3g')} | {fmt(ratio_t, '.3g')} | {_load_text(rs)} | {note} |")
    return lines


def real_table(records: list[dict]) -> list[str]:
    lines = ["| data set | N train / held out | tool | held-out pos mean (mm) | pos max (mm) | "
             "held-out rot mean (deg) | rot max (deg) | iterations | identify (s) | "
             "process (s) | peak RSS (MB) | pos ratio | rot ratio | identify-time ratio | "
             "load (1 min) | note |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    groups = _groups(records)
    starts = {}
    for key in sorted(groups, key=_rank):
        rs = groups[key]
        good = [r for r in rs if "error" not in r]
        robot, n, tool = key
        ours = [r for r in groups.get((robot, n, "ours"), []) if "error" not in r]
        if good and "start" in good[0] and robot not in starts:
            st, nv = good[0]["start"], good[0].get("n_heldout", "?")
            starts[robot] = True
            lines.append(f"| {robot} | {n} / {nv} | (start: nominal DH + our frames, "
                         f"uncalibrated) | {st['pos_mean_mm']:.4f} | {st['pos_max_mm']:.4f} | "
                         f"{st['rot_mean_deg']:.5f} | {st['rot_max_deg']:.4f} | — | — | — | — | "
                         "— | — | — | — | same start model for every tool |")
        note = _note(rs, good, tool)
        if not good:
            lines.append(f"| {robot} | {n} | {tool} | — | — | — | — | — | — | — | — | — | — | "
                         f"— | — | {note} |")
            continue
        g = good[0]
        rp = ro = rt = None
        if ours and tool != "ours":
            o = ours[0]
            rp, ro = g["pos_mean_mm"] / o["pos_mean_mm"], g["rot_mean_deg"] / o["rot_mean_deg"]
            rt = g["identify_s"] / o["identify_s"]
        lines.append(
            f"| {robot} | {n} / {g.get('n_heldout', '?')} | {tool} | {g['pos_mean_mm']:.4f} | "
            f"{g['pos_max_mm']:.4f} | {g['rot_mean_deg']:.5f} | {g['rot_max_deg']:.4f} | "
            f"{fmt(g['iterations'], '.0f')} | {fmt(g['identify_s'])} | {fmt(g['wall_s'], '.3g')} "
            f"| {fmt(g['maxrss_mb'], '.0f')} | {fmt(rp, '.4g')} | {fmt(ro, '.4g')} | "
            f"{fmt(rt, '.3g')} | {_load_text(rs)} | {note} |")
    return lines


def targets(records: list[dict]) -> list[str]:
    """The speed and accuracy targets against the peers, checked on the records
    (medians over seeds)."""
    groups = _groups([r for r in records if "error" not in r])
    peers_of: dict = {}
    for robot, n, tool in groups:
        if tool != "ours":
            peers_of.setdefault((robot, n), []).append(tool)
    lines = ["## Targets", "",
             f"\"Equal\" accuracy = within {EQUAL_REL:.0%} (relative) of the best peer; "
             "all comparisons use medians over the same seeds.", "",
             "**1. Accuracy equal or better than the best peer on every data set.**", ""]
    acc_ok, strict, loose, worst = True, 0, 0, 0.0
    for robot, n in sorted({(k[0], k[1]) for k in groups}):
        ours = groups.get((robot, n, "ours"))
        peers = sorted(peers_of.get((robot, n), []))
        if not ours:
            continue
        if not peers:
            lines.append(f"- {robot} N={n}: no peer can express it (ours only).")
            continue
        metrics = ([("pos_mean_mm", "held-out mean position", "mm"),
                    ("rot_mean_deg", "held-out mean orientation", "deg")]
                   if robot in REAL else [("tool_err_mean_mm", "4-point error mean", "mm")])
        for k, label, unit in metrics:
            o = _med(ours, k)
            best_tool = min(peers, key=lambda t, k=k: _med(groups[(robot, n, t)], k))
            b = _med(groups[(robot, n, best_tool)], k)
            rel = o / b - 1
            if o <= b:
                verdict, strict = "met (ours better or equal)", strict + 1
            elif rel <= EQUAL_REL:
                loose, worst = loose + 1, max(worst, rel)
                verdict = (f"met only as 'equal within {EQUAL_REL:.0%}': {best_tool} is "
                           f"{100 * rel:.2g} % lower")
            else:
                verdict, acc_ok = f"NOT met: {best_tool} is {100 * rel:.1f} % lower", False
            lines.append(f"- {robot} N={n}, {label}: ours {o:.5g} {unit}, best peer "
                         f"{best_tool} {b:.5g} {unit} → {verdict}.")
    verdict = "NOT met" if not acc_ok else (
        "met" if not loose else f"met only in the 'equal within {EQUAL_REL:.0%}' sense: ours is "
        f"lower or equal on {strict} comparison(s) and above the best peer on {loose}, by at "
        f"most {100 * worst:.2g} %")
    lines += ["", f"Overall: {verdict}.",
              "", "**2. Identification ≥ 100x faster than FIGAROH and pybotics, ≥ 20x faster "
              "than robotkinecal, at N = 100 (paper_6dof).**", ""]
    need = {"figaroh": 100, "pybotics": 100, "robotkinecal": 20}
    speed_ok = True
    ours = groups.get(("paper_6dof", 100, "ours"))
    for tool, k in need.items():
        peer = groups.get(("paper_6dof", 100, tool))
        if not (ours and peer):
            lines.append(f"- {tool}: no result.")
            continue
        seeds = {r["seed"] for r in peer}
        o = _med([r for r in ours if r["seed"] in seeds], "identify_s")
        ratio = _med(peer, "identify_s") / o
        ok = ratio >= k
        speed_ok &= ok
        lines.append(f"- {tool}: {ratio:.3g}x (needs {k}x) → {'met' if ok else 'NOT met'}.")
    lines += ["", f"Overall: {'met' if speed_ok else 'NOT met'}.", "",
              "**3. The lead growing with N (paper_6dof, identify-time ratio tool/ours).**", ""]
    grow_ok = True
    for tool in ("robotkinecal", "figaroh", "pybotics"):
        pts = []
        for n in (100, 1000, 10000):
            peer, ours = groups.get(("paper_6dof", n, tool)), groups.get(("paper_6dof", n, "ours"))
            if peer and ours:
                seeds = {r["seed"] for r in peer}
                pts.append((n, _med(peer, "identify_s") / _med(
                    [r for r in ours if r["seed"] in seeds], "identify_s")))
        if len(pts) < 2:
            lines.append(f"- {tool}: only N={pts[0][0] if pts else '—'} run; cannot tell.")
            continue
        ok = all(b[1] > a[1] for a, b in zip(pts, pts[1:], strict=False))  # noqa: RUF007
        grow_ok &= ok
        lines.append(f"- {tool}: " + ", ".join(f"N={n}: {r:.3g}x" for n, r in pts)
                     + f" → {'grows' if ok else 'does NOT grow monotonically'}.")
    lines += ["", f"Overall: {'met' if grow_ok else 'NOT met'} for the peers run at several N.",
              ""]
    return lines


def report(records: list[dict], setup_errors: dict, args) -> str:
    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        "# Peer calibration benchmark", "",
        f"Generated by `make bench-peers` (benchmarks/peers/run.py) on {now}.",
        f"Machine: {os.cpu_count()} CPUs (nproc), {cpu_model()}, Python "
        f"{platform.python_version()}, {platform.system()} {platform.release()}.", "",
        "Versions:", *[f"- {k}: {v}" for k, v in versions().items()], "",
        "Synthetic data: true robot = config/<robot>/strict.yaml, nominal = nominal.yaml; noisy "
        "calibration poses (0.02 mm, 0.0002 rad per axis), 1000 noise-free verification "
        "poses per seed; seeds 0, 1, 2. Accuracy = the paper's metric (max over the "
        "tool points (0,0,0), (100,0,0), (0,100,0), (0,0,100) mm of the true-vs-calibrated "
        "distance), mean and max over the verification poses; pos RMS = tool-origin "
        "position RMS. Times: identify = median over repeats of the identification call "
        "alone (imports, conversion, data loading excluded; a first call shorter than 5 s "
        "is an untimed warm-up, for every tool: common.timed / timed_inner); process = "
        "whole adapter process wall time; RSS = peak resident memory of the adapter "
        "process. Each cell is the median over seeds (max for the max column). Ratios are "
        "tool / ours on the same robot, N and seeds. Load = the 1-minute load average just "
        "before each adapter process started (range over the cell's processes). See "
        "README.md for conversions and settings.", "",
    ]
    if setup_errors:
        lines += ["## Peers that could not be installed", ""]
        for p, e in setup_errors.items():
            lines += [f"- {p}:", "", "```", e, "```", ""]
    notes = HERE / "notes.md"
    if notes.exists():
        lines += [notes.read_text().strip(), ""]
    synth = [r for r in records if r.get("robot") not in REAL]
    real = [r for r in records if r.get("robot") in REAL]
    lines += ["## Synthetic data (paper robots)", "", *synthetic_table(synth), ""]
    if real:
        lines += ["## Real data: two_axis_positioner", "",
                  "Source: ROS-Industrial `industrial_calibration` (Apache-2.0), "
                  "`examples/data/kinematic_calibration/{measurements.yaml,"
                  "pose_initial_guesses.yaml}`: a two-axis positioner carrying a target seen "
                  "by a fixed camera, 205 camera-measured 6-D target poses; read in place "
                  "from ../shared/datasets/two_axis_positioner (not copied into this "
                  "repository). gen_real.py: loading, nominal DH and split from "
                  "benchmarks/real_data.py (every fourth sample, index % 4 == 3, held out); "
                  "camera and target frames estimated on the training samples by "
                  "core.measurement.frames.estimate_frames (closed-form AX = YB + polish); "
                  "that model "
                  "(nominal DH + our frames, converted to mm) is every tool's start, each "
                  "peer's conversion checked against it to 1e-9. Whitening (ours, FIGAROH): "
                  "sigma = 1 mm, 0.005 rad (benchmarks/real_data.py's camera-level choice). "
                  "Errors against the held-out *measured* poses (so they include the "
                  "camera's noise): position |p_meas - p_cal|, orientation angle of "
                  "R_calᵀ R_meas. Identify time excludes the frame estimation (shared "
                  "start, ours only). Ratios tool / ours.", "", *real_table(real), ""]
    lines += targets(records)
    lines += ["Raw records: results.jsonl (one adapter JSON line each).", ""]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--tools", nargs="+", default=list(TOOLS))
    ap.add_argument("--robots", nargs="+", default=[*SYNTHETIC, *REAL])
    ap.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    ap.add_argument("--sizes", nargs="+", type=int, default=[100, 1000, 10000])
    ap.add_argument("--repeats", type=int, default=3, help="identification repeats (N<=1000)")
    ap.add_argument("--merge", action="store_true",
                    help="keep results.jsonl records of the cells not run now")
    ap.add_argument("--report-only", action="store_true",
                    help="run nothing: rewrite RESULTS.md from results.jsonl")
    a = ap.parse_args()
    if a.report_only:
        recs = [json.loads(ln) for ln in (HERE / "results.jsonl").read_text().splitlines()
                if ln.strip()]
        (HERE / "RESULTS.md").write_text(report(recs, {}, a))
        print(f"wrote {HERE / 'RESULTS.md'}")
        return
    setup_errors = {}
    for peer in PEERS:
        if peer in a.tools:
            err = setup(peer)
            if err:
                setup_errors[peer] = err
                print(f"!! {peer} not installable:\n{err}", flush=True)
    synth = [r for r in a.robots if r not in REAL]
    real = [r for r in a.robots if r in REAL]
    if synth:
        subprocess.run([sys.executable, str(HERE / "gen_data.py"), "--robots", *synth,
                        "--seeds", *map(str, a.seeds), "--sizes", *map(str, a.sizes)],
                       check=True, stdout=subprocess.DEVNULL)
    if real:
        g = subprocess.run([sys.executable, str(HERE / "gen_real.py")], capture_output=True,
                           text=True)
        if g.returncode != 0:
            print(f"!! real data set not written (skipped):\n{g.stderr[-1500:]}", flush=True)
            real = []
    cells = []  # (tool, robot, n, seed, data, repeats, timeout)
    for robot in [*synth, *real]:
        for n in ([None] if robot in REAL else a.sizes):
            for tool in a.tools:
                cap = CAPS[tool]
                if tool in setup_errors or (n is not None and n > cap["max_n"]):
                    continue
                if robot in REAL:
                    cells.append((tool, robot, None, 0, HERE / "data" / f"{robot}.npz",
                                  min(a.repeats, cap["repeats"]), cap["timeout"]))
                    continue
                for seed in a.seeds:
                    if cap["seeds"] is not None and seed not in cap["seeds"]:
                        continue
                    reps = min(a.repeats, cap["repeats"]) if n <= 1000 else 1
                    cells.append((tool, robot, n, seed,
                                  HERE / "data" / f"{robot}_s{seed}_n{n}.npz", reps,
                                  cap["timeout"]))
    records = []
    out = HERE / "results.jsonl"
    if a.merge and out.exists():
        records = [json.loads(ln) for ln in out.read_text().splitlines() if ln.strip()]
        rerun = {(t, r, n, s) for t, r, n, s, *_ in cells}
        rerun_real = {(t, r) for t, r, n, *_ in cells if n is None}
        records = [r for r in records
                   if (r["tool"], r.get("robot"), r.get("n"), r.get("seed")) not in rerun
                   and (r["tool"], r.get("robot")) not in rerun_real]
    with out.open("w") as f:
        for rec in records:
            f.write(json.dumps(rec) + "\n")
        for tool, robot, n, seed, data, reps, timeout in cells:
            rec = run_one(tool, data, reps, timeout)
            rec.setdefault("robot", robot)
            if n is not None:
                rec.setdefault("n", n)
            rec.setdefault("seed", seed)
            if robot in REAL:
                with np.load(data) as z:
                    rec.setdefault("n", int(z["n"]))
                    rec["n_heldout"] = len(z["verify_theta"])
                    rec["start"] = {k[len("start_"):]: float(z[k]) for k in z.files
                                    if k.startswith("start_")}
                    rec["frames_s"] = float(z["frames_s"])
            records.append(rec)
            f.write(json.dumps(rec) + "\n")
            f.flush()
            print(json.dumps({k: rec.get(k) for k in (
                "tool", "robot", "n", "seed", "tool_err_mean_mm", "pos_mean_mm",
                "identify_s", "wall_s", "load1", "error")}), flush=True)
    (HERE / "RESULTS.md").write_text(report(records, setup_errors, a))
    print(f"wrote {HERE / 'RESULTS.md'}")


if __name__ == "__main__":
    main()
