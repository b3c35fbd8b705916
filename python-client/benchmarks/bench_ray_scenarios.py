#!/usr/bin/env python3
"""Throughput of the scenario suite on Ray against the single-process commands, measured in one
run: ``halfcar-train benchmark --scenarios`` against ``python -m halfcar_gym.benchmark_ray
--scenarios``, and ``halfcar-train train --scenarios`` against ``python -m halfcar_gym.train_ray
--scenarios``, each pair run in turn (A, B, A, B, …) for ``--repeats`` rounds so that a noisy
(shared) machine slows both alike; the median of the per-round ratios is the headline, the
spread (min–max) beside it.

    python-client/.venv/bin/python python-client/benchmarks/bench_ray_scenarios.py \\
        [--repeats 3] [--policies passive,skyhook,lqr] [--seeds 64] [--generations 50]

Benchmark: the in-process time is the ``halfcar-train benchmark`` process's wall time (start,
planning, the runs, writing every file); the Ray time is ``benchmark_ray``'s planning, runs and
writing (``halfcar_gym.benchmark_ray.run_scenarios``) on ``--actors`` actors of one CPU each,
started once before the rounds (``ray.init``, the actors' start-up and that of benchmark_ray's
local worker, which plans and writes the grid, are reported apart). ``--niceness N`` sets
``RAY_worker_niceness`` (Ray runs its actors at nice 15 by default, below the single-process
command's 0: on a shared machine they then get less of the CPU). Throughput = the grid's car-steps / that time. The grids' own run times (``results.md``'s wall
time, the runs alone) are reported too.

Training: the seconds per generation are the differences of consecutive ``wall_s`` in
``log.csv`` (breeding, checkpoint, evaluation; the first generation, which builds the workers'
evaluators, and the held-out scenario benchmark at the end are left out); throughput = the
car-steps of a generation (population × the car-steps one individual drives on every scenario)
/ the mean seconds per generation. Each Ray actor also re-runs the passive car on its chunk's
roads: that work is Ray's cost, not counted as throughput.

Prints the CPU model and a Markdown table; ``--json FILE`` writes the rows.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

from halfcar_gym._server import find_train_binary


def _cpu_model() -> str:
    with open("/proc/cpuinfo") as f:
        return next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), platform.machine())


def per_generation(log: Path) -> list[float]:
    lines = log.read_text().splitlines()
    w = lines[0].split(",").index("wall_s")
    wall = [float(line.split(",")[w]) for line in lines[1:]]
    return [b - a for a, b in zip(wall[1:], wall[2:])]


def rust_bench(tb: str, args: list[str], out: Path) -> tuple[float, float]:
    """Wall seconds of the ``halfcar-train benchmark`` process, and of its grid's runs."""
    t0 = time.perf_counter()
    cmd = [tb, "benchmark", *args, "--out", str(out), "--quiet"]
    p = subprocess.run(cmd, check=True, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    m = re.search(r"([0-9.]+) s wall", p.stderr)
    return wall, float(m.group(1)) if m else float("nan")


def ray_bench(backend: object, writer: object, grid: dict, out: Path) -> tuple[float, float, int]:
    """Wall seconds of benchmark_ray's plan, runs and write; of its runs; the grid's car-steps."""
    from halfcar_gym import benchmark_ray

    t0 = time.perf_counter()
    n = len(backend.actors)  # type: ignore[attr-defined]
    runs_on = lambda t, d: backend.scenario_runs(grid, t, d)  # type: ignore[attr-defined]  # noqa: E731
    s = benchmark_ray.run_scenarios(runs_on, grid, out, n, writer=writer)
    return time.perf_counter() - t0, s["wall_s"], s["car_steps"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--scenarios", default="all")
    ap.add_argument("--policies", default="passive,skyhook,lqr")
    ap.add_argument("--seeds", type=int, default=64)
    ap.add_argument("--generations", type=int, default=50)
    ap.add_argument("--train-args", default="", help="further `train` options, space-separated")
    ap.add_argument("--actors", type=int, default=2)
    ap.add_argument("--cpus", type=int, default=os.cpu_count() or 2, help="CPUs of the local Ray cluster")
    ap.add_argument("--skip", choices=["benchmark", "train"], help="leave one of the two out")
    ap.add_argument(
        "--niceness",
        type=int,
        help="RAY_worker_niceness for the actors (Ray's default: 15, below the single-process command's 0)",
    )
    ap.add_argument("--json", help="write the rows as JSON")
    a = ap.parse_args()
    import ray

    from halfcar_gym import benchmark_ray
    from halfcar_gym.distributed import RayBackend
    from halfcar_gym.scoring import effective_config
    from halfcar_gym import _native
    from halfcar_gym._worker import NativeWorker
    from halfcar_gym.train_ray import Dispatch

    tb = find_train_binary()
    if tb is None:
        sys.exit("halfcar-train is not built (cargo build --release)")
    started = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    load0 = f"{os.getloadavg()[0]:.1f}"
    temp = tempfile.mkdtemp(prefix="halfcar-ray-")
    if a.niceness is not None:
        os.environ["RAY_worker_niceness"] = str(a.niceness)
    t0 = time.perf_counter()
    ray.init(num_cpus=a.cpus, include_dashboard=False, log_to_driver=False, _temp_dir=temp)
    backend = RayBackend(a.actors, num_cpus=1)
    backend.worker_threads()  # every actor and its worker started
    writer = NativeWorker()  # benchmark_ray's local worker (plans and writes the grid)
    writer.worker_threads()
    startup = time.perf_counter() - t0
    rows: list[dict] = []
    bench_args = ["--scenarios", a.scenarios, "--policies", a.policies, "--seeds", str(a.seeds)]
    train_args = ["--scenarios", a.scenarios, "--generations", str(a.generations), "-q", "--no-report"]
    train_args += a.train_args.split()
    try:
        with tempfile.TemporaryDirectory() as d:
            if a.skip != "benchmark":
                grid = benchmark_ray.scenario_grid(
                    effective_config(None, []), a.policies.split(","), a.scenarios.split(","), None, a.seeds, 0
                )
                rw, rg, yw, yg = [], [], [], []
                steps = 0
                for r in range(a.repeats):
                    w, g = rust_bench(tb, bench_args, Path(d) / f"rb{r}")
                    rw.append(w)
                    rg.append(g)
                    w, g, steps = ray_bench(backend, writer, grid, Path(d) / f"yb{r}")
                    yw.append(w)
                    yg.append(g)
                    print(f"benchmark round {r + 1}: in-process {rw[-1]:.2f} s, Ray {yw[-1]:.2f} s", file=sys.stderr)
                ratios = [x / y for x, y in zip(rw, yw)]
                rows.append(
                    {
                        "what": "benchmark --scenarios",
                        "car_steps": steps,
                        "in_process_s": statistics.median(rw),
                        "ray_s": statistics.median(yw),
                        "in_process_car_steps_per_s": steps / statistics.median(rw),
                        "ray_car_steps_per_s": steps / statistics.median(yw),
                        "ratio": statistics.median(ratios),
                        "ratios_per_round": ratios,
                        "runs_only_s": [statistics.median(rg), statistics.median(yg)],
                        "runs_only_ratio": statistics.median(x / y for x, y in zip(rg, yg)),
                    }
                )
            if a.skip != "train":
                # the car-steps of one individual per generation, from the run's own evaluator
                rt, yt = [], []
                per_ind = pop = 0
                for r in range(a.repeats):
                    out = Path(d) / f"rt{r}"
                    subprocess.run([tb, "train", *train_args, "--out", str(out)], check=True, capture_output=True)
                    rt.append(statistics.fmean(per_generation(out / "log.csv")))
                    shutil.rmtree(out, ignore_errors=True)
                    out = Path(d) / f"yt{r}"
                    disp = Dispatch(backend)  # what train_ray.train runs, kept for its call log
                    assert _native.train([*train_args, "--out", str(out)], disp) == 0
                    yt.append(statistics.fmean(per_generation(out / "log.csv")))
                    # a generation's call: (wall, slowest actor, individuals, car-steps per individual)
                    _, _, pop, per_ind = disp.calls[0]
                    shutil.rmtree(out, ignore_errors=True)
                    print(
                        f"train round {r + 1}: in-process {rt[-1] * 1e3:.1f} ms, "
                        f"Ray {yt[-1] * 1e3:.1f} ms per generation",
                        file=sys.stderr,
                    )
                ratios = [x / y for x, y in zip(rt, yt)]
                steps = pop * per_ind
                rows.append(
                    {
                        "what": f"train --scenarios ({a.generations} generations, population {pop})",
                        "car_steps": steps,
                        "in_process_s": statistics.median(rt),
                        "ray_s": statistics.median(yt),
                        "in_process_car_steps_per_s": steps / statistics.median(rt),
                        "ray_car_steps_per_s": steps / statistics.median(yt),
                        "ratio": statistics.median(ratios),
                        "ratios_per_round": ratios,
                    }
                )
    finally:
        writer.close()
        backend.close()
        ray.shutdown()
        shutil.rmtree(temp, ignore_errors=True)
    print(
        f"\nMachine: {_cpu_model()}, {os.cpu_count()} CPUs; started {started}; Ray: {a.actors} actors × 1 CPU on a "
        f"local cluster of {a.cpus} CPUs, RAY_worker_niceness {os.environ.get('RAY_worker_niceness', '15 (default)')} "
        f"(ray.init + actors, their workers and the driver's worker started: {startup:.1f} s, once, not timed below); "
        f"medians of {a.repeats} alternated rounds; --scenarios {a.scenarios}; load average before/after "
        f"{load0} / {os.getloadavg()[0]:.1f}\n"
    )
    print("| command | car-steps | single process s | Ray s | single process M car-steps/s | Ray M car-steps/s "
          "| Ray / single process (median; rounds) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        per = ", ".join(f"{x:.3f}" for x in r["ratios_per_round"])
        unit = " (per generation)" if r["what"].startswith("train") else ""
        print(
            f"| {r['what']}{unit} | {r['car_steps']} | {r['in_process_s']:.3f} | {r['ray_s']:.3f} "
            f"| {r['in_process_car_steps_per_s'] / 1e6:.2f} | {r['ray_car_steps_per_s'] / 1e6:.2f} "
            f"| **{100 * r['ratio']:.1f} %** ({per}) |"
        )
    for r in rows:
        if "runs_only_s" in r:
            x, y = r["runs_only_s"]
            print(f"\nbenchmark, the runs alone (results.md's wall time): single process {x:.2f} s, Ray {y:.2f} s, "
                  f"ratio {100 * r['runs_only_ratio']:.1f} %")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"started": started, "cpu": _cpu_model(), "startup_s": startup, "rows": rows}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
