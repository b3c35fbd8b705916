#!/usr/bin/env python3
"""Car-steps/s of the Python VectorEnv (zero-copy and copy) at N = 1, 64, 4096, against the Rust
in-process env measured in the same run (`halfcar-env bench-ipc --json`, its `local` rows: a
`BatchEnv` stepped in-process) and against gymnasium's SyncVectorEnv over a pure-Python single-car
model of the same physics. Prints a Markdown table.

    python-client/.venv/bin/python python-client/benchmarks/bench_vector.py [--seconds 2] [--cars 1,64,4096]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

import gymnasium as gym
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from pure_python_env import PurePythonHalfCar

from halfcar_gym import HalfCarVectorEnv, find_binary


def measure(step, n: int, seconds: float, warmup: int = 200) -> dict[str, float]:
    for _ in range(warmup):
        step()
    lat = []
    t_end = time.perf_counter() + seconds
    t0 = time.perf_counter_ns()
    clock = time.perf_counter_ns
    while True:
        a = clock()
        step()
        b = clock()
        lat.append(b - a)
        if len(lat) % 64 == 0 and time.perf_counter() > t_end:
            break
    total = (clock() - t0) / 1e9
    arr = np.array(lat) / 1e3
    return {
        "median_us": float(np.median(arr)),
        "p99_us": float(np.percentile(arr, 99)),
        "car_steps_per_s": n * len(lat) / total,
        "steps": len(lat),
    }


def bench_python(n: int, copy: bool, seconds: float) -> dict[str, float]:
    env = HalfCarVectorEnv(n, copy=copy)
    try:
        env.reset(seed=0)
        a = np.zeros((n, 2), np.float32)
        return measure(lambda: env.step(a), n, seconds)
    finally:
        env.close()


def bench_sync(n: int, seconds: float) -> dict[str, float]:
    env = gym.vector.SyncVectorEnv([PurePythonHalfCar for _ in range(n)])
    try:
        env.reset(seed=0)
        a = np.zeros((n, 2), np.float32)
        return measure(lambda: env.step(a), n, seconds, warmup=max(2, 200 // n))
    finally:
        env.close()


def bench_rust(cars: list[int], seconds: float) -> dict[tuple[int, str], dict[str, float]]:
    cmd = [
        find_binary(),
        "bench-ipc",
        "--json",
        "--rounds",
        "1",
        "--seconds",
        str(seconds),
        "--cars",
        ",".join(map(str, cars)),
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, timeout=600).stdout
    rows = {}
    for line in out.splitlines():
        if line.startswith("{"):
            r = json.loads(line)
            rows[(int(r["cars"]), r["env"])] = r
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cars", default="1,64,4096")
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--sync-seconds", type=float, default=1.0)
    ap.add_argument("--json", action="store_true", help="also print one JSON line per row")
    args = ap.parse_args()
    cars = [int(c) for c in args.cars.split(",")]
    rust = bench_rust(cars, args.seconds)
    rows = []
    for n in cars:
        local = rust[(n, "local")]
        sync = bench_sync(n, args.sync_seconds)
        res = {
            "Rust in-process (BatchEnv)": local,
            "Rust RemoteEnv (shm)": rust.get((n, "ipc")),
            "Python VectorEnv zero-copy": bench_python(n, False, args.seconds),
            "Python VectorEnv copy": bench_python(n, True, args.seconds),
            "SyncVectorEnv, pure-Python car": sync,
        }
        for label, r in res.items():
            if r is None:
                continue
            rows.append(
                (
                    n,
                    label,
                    r,
                    r["car_steps_per_s"] / local["car_steps_per_s"],
                    r["car_steps_per_s"] / sync["car_steps_per_s"],
                )
            )
    print(
        f"\nMachine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, "
        f"Python {platform.python_version()}; {args.seconds} s per row; actions all zero (policy excluded)\n"
    )
    print("| N | env | median step µs | p99 step µs | car-steps/s | vs Rust in-process | vs SyncVectorEnv |")
    print("|---:|---|---:|---:|---:|---:|---:|")
    for n, label, r, vr, vs in rows:
        print(
            f"| {n} | {label} | {r['median_us']:.1f} | {r['p99_us']:.1f} | {r['car_steps_per_s']:.3g} | "
            f"{100 * vr:.1f} % | {vs:.0f}× |"
        )
        if args.json:
            print(json.dumps({"cars": n, "env": label, **r}), file=sys.stderr)
    print()
    by = {(n, label): (r, vr, vs) for n, label, r, vr, vs in rows}
    checks = []
    if (1, "Python VectorEnv zero-copy") in by:
        m = by[(1, "Python VectorEnv zero-copy")][0]["median_us"]
        checks.append((f"N = 1 median step {m:.1f} µs ≤ 30 µs", m <= 30))
    for mode in ("zero-copy", "copy"):
        if (4096, f"Python VectorEnv {mode}") in by:
            _, vr, vs = by[(4096, f"Python VectorEnv {mode}")]
            checks.append((f"N = 4096 {mode}: {100 * vr:.0f} % of Rust in-process (target ≥ 50 %)", vr >= 0.5))
            checks.append((f"N = 4096 {mode}: {vs:.0f}× SyncVectorEnv (target ≥ 100×)", vs >= 100))
    for text, ok in checks:
        print(f"- {'PASS' if ok else 'MISS'}: {text}")


if __name__ == "__main__":
    main()
