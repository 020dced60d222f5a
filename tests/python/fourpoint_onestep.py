#!/usr/bin/env python3
"""Independent numpy reference for `cellcal evaluate four-point`'s one-step rows.

The report's 5.1.4 setup: true TCP [10, -20, 40] mm, the four poses of Table 5, Gaussian
noise on the flange position (mm) and on the Euler ZYX angles (deg). For each noise level it
solves every sample set by one-step least squares, stacking [R_i | -I][t; f] = -p_i and
calling numpy.linalg.lstsq (no code shared with the Rust implementation), and prints JSON:
{"rows": [{"sigma_position_mm", "sigma_orientation_deg", "method": "one-step",
"accuracy_mean_mm", "accuracy_std_mm", "mean_error_mean_mm", "samples"}, ...]}.

Usage: fourpoint_onestep.py [--samples N] [--seed S] [--levels "0.1:0,0.05:0.05,..."]
"""
import argparse
import json
import time

import numpy as np

TABLE5 = [
    ([882.012, -548.926, 727.000], [0.552115, 0.551683, -0.543629, -0.308678]),
    ([889.155, -556.921, 723.499], [0.500194, 0.645727, -0.252489, -0.518741]),
    ([869.674, -558.681, 742.269], [0.386907, 0.832488, -0.248404, -0.309132]),
    ([848.732, -537.252, 730.856], [0.448262, 0.679156, -0.577429, 0.066217]),
]
TRUE_TCP = np.array([10.0, -20.0, 40.0])
DEFAULT_LEVELS = "0.1:0,0.1:0.01,0.05:0.05,0.02:0.05,0:0.05,0:0.1"


def quat_to_matrix(q):
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def euler_zyx(r):
    """(z, y, x) radians with R = Rz(z) Ry(y) Rx(x)."""
    y = np.arcsin(np.clip(-r[2, 0], -1.0, 1.0))
    z = np.arctan2(r[1, 0], r[0, 0])
    x = np.arctan2(r[2, 1], r[2, 2])
    return z, y, x


def from_euler_zyx(z, y, x):
    cz, sz, cy, sy, cx, sx = np.cos(z), np.sin(z), np.cos(y), np.sin(y), np.cos(x), np.sin(x)
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return rz @ ry @ rx


def one_step(rots, positions):
    n = len(rots)
    a = np.zeros((3 * n, 6))
    b = np.zeros(3 * n)
    for i, (r, p) in enumerate(zip(rots, positions)):
        a[3 * i:3 * i + 3, :3] = r
        a[3 * i:3 * i + 3, 3:] = -np.eye(3)
        b[3 * i:3 * i + 3] = -p
    x, *_ = np.linalg.lstsq(a, b, rcond=None)
    return x[:3], x[3:]


def mean_error(rots, positions, tcp):
    tips = np.array([r @ tcp + p for r, p in zip(rots, positions)])
    return float(np.mean(np.linalg.norm(tips - tips.mean(axis=0), axis=1)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=5000)
    ap.add_argument("--seed", type=int, default=12345)
    ap.add_argument("--levels", default=DEFAULT_LEVELS)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    rots = [quat_to_matrix(q) for _, q in TABLE5]
    _, fixed = one_step(rots, [np.array(p) for p, _ in TABLE5])
    # Exact poses: the printed Table 5 rounded its positions; rebuild them from the truth.
    positions = [fixed - r @ TRUE_TCP for r in rots]
    eulers = [euler_zyx(r) for r in rots]
    rows = []
    started = time.perf_counter()
    for level in args.levels.split(","):
        sp, so = (float(v) for v in level.split(":"))
        acc, err = [], []
        for _ in range(args.samples):
            noisy_r, noisy_p = [], []
            for (z, y, x), p in zip(eulers, positions):
                d = np.radians(rng.normal(0.0, so, 3)) if so > 0 else np.zeros(3)
                noisy_r.append(from_euler_zyx(z + d[0], y + d[1], x + d[2]))
                noisy_p.append(p + rng.normal(0.0, sp, 3))
            tcp, _ = one_step(noisy_r, noisy_p)
            acc.append(np.linalg.norm(tcp - TRUE_TCP))
            err.append(mean_error(noisy_r, noisy_p, tcp))
        acc = np.array(acc)
        rows.append({
            "sigma_position_mm": sp,
            "sigma_orientation_deg": so,
            "method": "one-step",
            "accuracy_mean_mm": float(acc.mean()),
            "accuracy_max_mm": float(acc.max()),
            "accuracy_min_mm": float(acc.min()),
            "accuracy_std_mm": float(acc.std(ddof=1)),
            "mean_error_mean_mm": float(np.mean(err)),
            "samples": args.samples,
        })
    elapsed = time.perf_counter() - started
    print(json.dumps({"rows": rows, "elapsed_s": elapsed}))


if __name__ == "__main__":
    main()
