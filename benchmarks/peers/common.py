"""Shared by every adapter (numpy + stdlib only: it runs in each peer's venv).

Adapters read one .npz written by gen_data.py, convert the nominal model, check
the converted nominal forward kinematics against ours (check_theta/check_poses,
1e-9), calibrate, and print one JSON line via emit().
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import sys
import time
from pathlib import Path

import numpy as np

T0 = time.perf_counter()
TOOL_POINTS = np.array([[0, 0, 0], [100, 0, 0], [0, 100, 0], [0, 0, 100]], float)  # mm
FK_TOL = 1e-9


def load(path: str | Path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def tool_point_errors(g_true: np.ndarray, g_cal: np.ndarray) -> np.ndarray:
    """Per pose, the max over the four tool points of |g_true p − g_cal p| (mm)."""
    pt = np.einsum("mij,kj->mki", g_true[:, :3, :3], TOOL_POINTS) + g_true[:, None, :3, 3]
    pc = np.einsum("mij,kj->mki", g_cal[:, :3, :3], TOOL_POINTS) + g_cal[:, None, :3, 3]
    return np.linalg.norm(pt - pc, axis=2).max(axis=1)


def rotation_angles_deg(g_a: np.ndarray, g_b: np.ndarray) -> np.ndarray:
    """Per pose the angle of R_aᵀ R_b (deg), as 2 asin(‖R_a − R_b‖_F / 2√2) (exact
    for small angles, unlike acos of the trace)."""
    f = np.linalg.norm(g_a[:, :3, :3] - g_b[:, :3, :3], axis=(1, 2))
    return np.degrees(2 * np.arcsin(np.clip(f / (2 * np.sqrt(2)), 0, 1)))


def accuracy(g_true: np.ndarray, g_cal: np.ndarray) -> dict:
    """Paper metric + tool-origin position and orientation errors against g_true
    (the noise-free verification poses, or a real set's held-out measured poses)."""
    e = tool_point_errors(g_true, g_cal)
    dp = np.linalg.norm(g_true[:, :3, 3] - g_cal[:, :3, 3], axis=1)
    ang = rotation_angles_deg(g_true, g_cal)
    return {"tool_err_mean_mm": float(e.mean()), "tool_err_max_mm": float(e.max()),
            "pos_rms_mm": float(np.sqrt(np.mean(dp**2))),
            "pos_mean_mm": float(dp.mean()), "pos_max_mm": float(dp.max()),
            "rot_mean_deg": float(ang.mean()), "rot_max_deg": float(ang.max())}


def check_nominal(g_peer: np.ndarray, g_ours: np.ndarray, what: str) -> float:
    """Max difference of the converted nominal FK from ours; exit if > 1e-9."""
    dp = np.abs(g_peer[:, :3, 3] - g_ours[:, :3, 3]).max()
    dr = np.abs(g_peer[:, :3, :3] - g_ours[:, :3, :3]).max()
    err = float(max(dp, dr))
    if not err <= FK_TOL:
        emit({"error": f"{what}: converted nominal FK differs from ours by {err:.3e} "
                       f"(position {dp:.3e} mm, rotation {dr:.3e})"})
        sys.exit(3)
    return err


WARM_UP_BELOW_S = 5.0  # a first call shorter than this is repeated untimed, for every tool


def timed(fn, repeats: int):
    """Run fn() `repeats` times; (last result, median seconds, all seconds).

    A fast first call is a warm-up (lazy imports, caches, thread pools) and is not
    counted; a slow one (pybotics, FIGAROH at large N) counts, to keep run times sane."""
    t = time.perf_counter()
    out = fn()
    first = time.perf_counter() - t
    if first >= WARM_UP_BELOW_S:
        return out, first, [first]
    times = []
    for _ in range(max(repeats, 1)):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return out, statistics.median(times), times


def timed_inner(fn, repeats: int):
    """As timed(), for an fn that times its own identification section and returns
    (result, seconds) (FIGAROH: construction and CSV loading excluded). The same
    warm-up rule: a first section shorter than WARM_UP_BELOW_S is not counted."""
    out, first = fn()
    if first >= WARM_UP_BELOW_S:
        return out, first, [first]
    times = []
    for _ in range(max(repeats, 1)):
        out, s = fn()
        times.append(s)
    return out, statistics.median(times), times


def arguments() -> tuple[dict, int]:
    """An adapter's command line, ``DATA [--repeats N]``: the loaded data set and N."""
    ap = argparse.ArgumentParser()
    ap.add_argument("data")
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    return load(a.data), a.repeats


def skipped_unless_revolute(d, tool: str, why: str) -> bool:
    """For a chain with other than revolute joints, emit the record saying why the tool
    cannot run it and return True (the adapter then stops)."""
    if all(t == "revolute" for t in d["nominal_types"]):
        return False
    emit({"tool": tool, "robot": str(d["robot"]), "n": int(d["n"]), "seed": int(d["seed"]),
          "error": why})
    return True


def emit(record: dict) -> None:
    record.setdefault("process_s", time.perf_counter() - T0)
    record.setdefault("maxrss_mb", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)
    print(json.dumps(record), flush=True)


# ---------------------------------------------------------------- POE geometry
def skew(w):
    return np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])


def twist_exp(xi: np.ndarray, q: float) -> np.ndarray:
    v, w = xi[:3], xi[3:]
    g = np.eye(4)
    if np.linalg.norm(w) < 1e-12:
        g[:3, 3] = v * q
        return g
    k = skew(w)
    r = np.eye(3) + np.sin(q) * k + (1 - np.cos(q)) * k @ k
    g[:3, :3] = r
    g[:3, 3] = (np.eye(3) - r) @ np.cross(w, v) + np.outer(w, w) @ v * q
    return g


def poe_fk(twists: np.ndarray, tool: np.ndarray, theta: np.ndarray) -> np.ndarray:
    out = np.empty((len(theta), 4, 4))
    for m, th in enumerate(theta):
        g = np.eye(4)
        for xi, q in zip(twists, th, strict=True):
            g = g @ twist_exp(xi, q)
        out[m] = g @ tool
    return out


def axis_lines(twists: np.ndarray):
    """(direction, point closest to the origin) of each revolute twist."""
    lines = []
    for xi in twists:
        v, w = xi[:3], xi[3:]
        if np.linalg.norm(w) < 1e-12:
            raise ValueError("prismatic joint: not handled by this conversion")
        w = w / np.linalg.norm(w)
        lines.append((w, np.cross(w, v)))  # v = −w × p  ⇒  p⊥ = w × v
    return lines


def mdh_frames(twists: np.ndarray, tool: np.ndarray):
    """Joint frames at zero configuration in the modified-DH (Craig) layout.

    Frame i has z along joint axis i and x along the common normal from axis i
    to axis i+1, with its origin at that normal's foot on axis i (parallel axes:
    the foot nearest the previous origin; intersecting: the intersection). The
    last frame takes its x from the tool's, projected. Returns a list of 4x4.
    """
    lines = axis_lines(twists)
    n = len(lines)
    frames = []
    prev_origin = np.zeros(3)
    for i in range(n):
        z, p = lines[i]
        if i + 1 < n:
            z2, p2 = lines[i + 1]
            c = np.cross(z, z2)
            if np.linalg.norm(c) < 1e-9:  # parallel: origin under the previous one
                o = p + z * np.dot(prev_origin - p, z)
                d = (p2 - o) - z * np.dot(p2 - o, z)
                x = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-9 else None
            else:  # closest points of two skew / intersecting lines
                a = np.array([[z @ z, -z @ z2], [z @ z2, -z2 @ z2]])
                s, t = np.linalg.solve(a, [(p2 - p) @ z, (p2 - p) @ z2])
                o = p + s * z
                d = (p2 + t * z2) - o
                x = d / np.linalg.norm(d) if np.linalg.norm(d) > 1e-9 else c / np.linalg.norm(c)
        else:
            o = p + z * np.dot(tool[:3, 3] - p, z)
            x = None
        if x is None:  # any direction normal to z: the tool's x (or y), projected
            for cand in (tool[:3, 0], tool[:3, 1]):
                d = cand - z * np.dot(cand, z)
                if np.linalg.norm(d) > 1e-6:
                    x = d / np.linalg.norm(d)
                    break
        f = np.eye(4)
        f[:3, 0], f[:3, 2], f[:3, 1] = x, z, np.cross(z, x)
        f[:3, 3] = o
        frames.append(f)
        prev_origin = o
    return frames


def inv(g):
    out = np.eye(4)
    out[:3, :3] = g[:3, :3].T
    out[:3, 3] = -g[:3, :3].T @ g[:3, 3]
    return out


def poe_to_mdh(twists: np.ndarray, tool: np.ndarray):
    """Nominal POE → (world frame, MDH rows (alpha, a, theta, d), tool), Craig's
    convention T = W · Π Rx(α)Tx(a)Rz(θ+q)Tz(d) · tool, as pybotics uses.

    World = frame 1 (so row 1 is all zeros); row i>1 comes from frames i−1, i.
    """
    frames = mdh_frames(twists, tool)
    rows = [(0.0, 0.0, 0.0, 0.0)]
    for f0, f1 in zip(frames[:-1], frames[1:], strict=True):  # noqa: RUF007
        rel = inv(f0) @ f1
        x0 = np.array([1.0, 0, 0])
        # rel = Rx(α) Tx(a) Rz(θ) Tz(d): z1 in frame 0 is (0, −sin α, cos α)
        z1 = rel[:3, 2]
        alpha = np.arctan2(-z1[1], z1[2])
        a = rel[:3, 3] @ x0
        d = rel[:3, 3] @ z1
        # x1 in frame 0 = Rx(α) (cos θ, sin θ, 0)
        x1 = rel[:3, 0]
        rx = np.array([[1, 0, 0], [0, np.cos(alpha), -np.sin(alpha)],
                       [0, np.sin(alpha), np.cos(alpha)]])
        xl = rx.T @ x1
        theta = np.arctan2(xl[1], xl[0])
        rows.append((float(alpha), float(a), float(theta), float(d)))
    return frames[0], np.array(rows), inv(frames[-1]) @ tool, frames
