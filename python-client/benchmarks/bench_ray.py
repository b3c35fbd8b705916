#!/usr/bin/env python3
"""Scaling of the Ray population evaluator: a generation of the `neuro` preset (64 individuals ×
8 roads × 3 s at 2 ms: 1500 control steps of 512 cars) on 1 and 2 Ray actors, against the same
generation in one process without Ray (`LocalBackend`) and the Rust trainer's in-process evaluator
(`halfcar-train train`'s per-generation wall time), all in the same run. Prints a Markdown table
and writes it as JSON with `--json FILE`.

    python-client/.venv/bin/python python-client/benchmarks/bench_ray.py [--generations 5] [--spin 0.002,0]

Per generation: wall seconds (median), car-steps/s, and Ray's overhead = the driver's wall time
minus the slowest actor's own time (scheduling, argument and result transfer).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from halfcar_gym._server import find_train_binary
from halfcar_gym.neuro import LocalBackend, Preset, effective_config


def generations(backend, cfg, preset, genes, n):
    walls = []
    for g in range(n + 1):
        t0 = time.perf_counter()
        backend.evaluate(cfg, preset.arch, preset.roads, genes, 1000 + g)
        if g:  # the first call starts the servers
            walls.append(time.perf_counter() - t0)
    return walls


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--generations", type=int, default=5)
    ap.add_argument("--spin", default="0.002,0", help="comma-separated client/server spin times to compare, s")
    ap.add_argument("--actors", default="1,2")
    ap.add_argument("--json", help="write the rows as JSON")
    a = ap.parse_args()
    import ray

    from halfcar_gym.distributed import RayBackend

    p = Preset.neuro()
    cfg = p.train_config(effective_config(None, []))
    od = 9
    genes = np.random.default_rng(0).normal(0, 0.3, (p.ga.population, p.arch.genes(od)))
    steps = round(p.train_duration / p.train_dt)
    car_steps = p.ga.population * p.roads * steps
    rows = []

    def row(name: str, walls: list[float], overhead: list[float] | None = None) -> None:
        med = statistics.median(walls)
        rows.append(
            {
                "evaluator": name,
                "wall_s_median": med,
                "car_steps_per_s": car_steps / med,
                "ray_overhead_s_median": statistics.median(overhead) if overhead else None,
            }
        )
        print(f"{name}: {med:.3f} s/generation, {car_steps / med / 1e6:.2f} M car-steps/s", file=sys.stderr)

    spins = [float(s) for s in a.spin.split(",")]
    for spin in spins:
        b = LocalBackend(spin=spin)
        row(f"one process, no Ray (spin {spin * 1e3:g} ms)", generations(b, cfg, p, genes, a.generations))
        b.close()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        for spin in spins:
            for n in [int(x) for x in a.actors.split(",")]:
                b = RayBackend(n, spin=spin)
                w = generations(b, cfg, p, genes, a.generations)
                t = b.timings[-a.generations :]
                row(f"Ray, {n} actor{'s' if n > 1 else ''} (spin {spin * 1e3:g} ms)", w, [x[0] - x[1] for x in t])
                b.close()
    finally:
        ray.shutdown()
    tb = find_train_binary()
    if tb:
        with tempfile.TemporaryDirectory() as d:
            subprocess.run(
                [tb, "train", "--generations", str(a.generations + 1), "--out", d, "-q", "--no-report"],
                check=True,
                capture_output=True,
            )
            wall = [float(line.split(",")[7]) for line in open(os.path.join(d, "log.csv")).read().splitlines()[1:]]
            per = [b - c for b, c in zip(wall[1:], wall[:-1])]
            row("Rust halfcar-train, in-process (2 threads)", per)
    print(
        f"\nMachine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPUs; {car_steps} car-steps per generation\n"
    )
    print("| evaluator | s / generation (median) | car-steps/s | Ray overhead / generation |")
    print("|---|---|---|---|")
    for r in rows:
        oh = f"{r['ray_overhead_s_median'] * 1e3:.1f} ms" if r["ray_overhead_s_median"] is not None else "-"
        print(f"| {r['evaluator']} | {r['wall_s_median']:.3f} | {r['car_steps_per_s'] / 1e6:.2f} M | {oh} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"car_steps_per_generation": car_steps, "rows": rows}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
