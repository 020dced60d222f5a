#!/usr/bin/env python3
"""Times peers of `cellcal solve four-point` on the same inputs as benches/fourpoint.rs:
scikit-surgerycalibration's pivot_calibration_aos (if installed) and a plain numpy
one-step least squares, for Table 5's 4 poses and 100 synthetic poses.

Not a test: run by hand for docs/performance.md.
Usage: python3 tests/python/bench_pivot.py
"""
import math
import timeit

import numpy as np

from fourpoint_onestep import TABLE5, quat_to_matrix, from_euler_zyx, one_step


def table5_matrices():
    out = []
    for p, q in TABLE5:
        m = np.eye(4)
        m[:3, :3] = quat_to_matrix(q)
        m[:3, 3] = p
        out.append(m)
    return np.array(out)


def many_matrices(n):
    """The same 100-pose set as benches/fourpoint.rs::many_poses."""
    tcp = np.array([10.0, -20.0, 40.0])
    fixed = np.array([850.0, -570.0, 700.0])
    out = []
    for i in range(n):
        a = float(i)
        r = from_euler_zyx(
            math.radians((a * 37.0) % 360.0 - 180.0),
            math.radians(180.0 + 25.0 * math.sin(a * 0.7)),
            math.radians(25.0 * math.cos(a * 1.3)),
        )
        jitter = np.array([math.sin(a * 1.7), math.cos(a * 2.3), math.sin(a * 0.9)]) * 0.02
        m = np.eye(4)
        m[:3, :3] = r
        m[:3, 3] = fixed - r @ tcp + jitter
        out.append(m)
    return np.array(out)


def per_call_us(fn, number):
    best = min(timeit.repeat(fn, number=number, repeat=5))
    return best / number * 1e6


def main():
    sets = {"4 (Table 5)": table5_matrices(), "100": many_matrices(100)}
    try:
        from sksurgerycalibration.algorithms.pivot import pivot_calibration_aos
    except ImportError:
        pivot_calibration_aos = None
    for name, mats in sets.items():
        rots = [m[:3, :3] for m in mats]
        pos = [m[:3, 3] for m in mats]
        us = per_call_us(lambda: one_step(rots, pos), 2000)
        print(f"numpy one-step lstsq, {name} poses: {us:.1f} us")
        if pivot_calibration_aos is not None:
            us = per_call_us(lambda: pivot_calibration_aos(mats), 2000)
            tcp = pivot_calibration_aos(mats)[0].ravel()
            print(f"sksurgerycalibration pivot_calibration_aos, {name} poses: {us:.1f} us (tcp {np.round(tcp, 4)})")


if __name__ == "__main__":
    main()
