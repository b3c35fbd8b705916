#!/usr/bin/env python3
"""Issue 27's speed ratio: the Rust in-process step against the numpy peer (``numpy_peer.py``, a
batched numpy implementation of the same model and step), measured in one run at N = 1, 64, 4096
in float64 and float32. Prints a Markdown table with the ratios Rust / numpy.

    python-client/.venv/bin/python python-client/benchmarks/bench_peer.py [--seconds 4] [--rounds 8] [--cars 1,64,4096] [--precisions f64,f32]

The Rust rows are ``halfcar-env bench-ipc --local-only --json`` 's ``local`` rows (a ``BatchEnv``
stepped in-process, all-zero actions, 200 ms of warm-up, then the round's seconds of steps; median
and p99 of the step latency, car-steps/s = cars × steps / elapsed), with
``--set sim.precision=f64|f32``: a binary without that key makes the script stop before measuring
anything. The numpy rows are timed the same way.

Each row's ``--seconds`` are split into ``--rounds`` alternating numpy/Rust rounds, and the table
gives the median over the rounds of each figure and of each round's ratio (with the lowest and
highest round's ratio): the shared 2-vCPU VMs this runs on change speed by up to 2× for seconds to
minutes at a time, and one long row per side put such a phase on one side only (the same binary
measured 18.4 µs and 29.2 µs per 4096-car step in two runs a minute apart). The peer accumulates
its metrics from the first step (``warmup=0``), since the
Rust step does that work in its warm-up too (masked).

numpy runs on one thread here: the script sets ``OPENBLAS_NUM_THREADS=1`` (unless it is set) before
numpy starts, since OpenBLAS's two threads made the peer's step 8× (float64) and 4× (float32)
slower at N = 4096 on the 2-vCPU EPYC (the thin products hand more work over than they share). The
Rust env steps N > 256 cars on both cores, as it does for its users; ``RAYON_NUM_THREADS=1`` in the
environment makes it step on one (the ratio per core, which does not depend on how fast the host
lets the two vCPUs hand a step over).
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

from numpy_peer import NumpyHalfCars  # noqa: E402

from halfcar_gym import find_binary  # noqa: E402

DTYPES = {"f64": np.float64, "f32": np.float32}
#: issue 27: "In-process f32 step at N = 4096 ≥ 20× the numpy peer"
TARGET_CARS, TARGET_RATIO = 4096, 20.0


def measure(step: Callable[[], object], n: int, seconds: float) -> dict[str, float]:
    """Median and p99 step latency (µs) and car-steps/s over ``seconds`` after 200 ms of warm-up:
    what ``bench-ipc``'s ``measure`` does for the Rust rows."""
    clock = time.perf_counter
    warm = clock() + 0.2
    while clock() < warm:
        step()
    lat = []
    start = clock()
    end = start + seconds
    while True:
        t = clock()
        step()
        done = clock()
        lat.append(done - t)
        if done >= end:
            break
    total = clock() - start
    us = np.array(lat) * 1e6
    return {
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "car_steps_per_s": n * len(lat) / total,
        "steps": len(lat),
    }


def numpy_stepper(n: int, dtype: type) -> Callable[[], object]:
    env = NumpyHalfCars(n, dtype, seed=0, warmup=0.0)
    env.reset()
    a = np.zeros((n, 2), np.float32)
    return lambda: env.step(a)


def precision_args(precision: str) -> list[str]:
    """The config option of a precision, given for both (the env's default is f32)."""
    return ["--set", f"sim.precision={precision}"]


def check_binary(binary: str, precisions: list[str]) -> None:
    """Stops with a clear message when the binary refuses a precision's config (a build from before
    ``sim.precision``), before anything is measured."""
    for p in precisions:
        r = subprocess.run(
            [binary, "config", *precision_args(p)], check=False, capture_output=True, text=True, timeout=60
        )
        if r.returncode != 0:
            reason = r.stderr.strip().splitlines()[-1] if r.stderr.strip() else f"exit code {r.returncode}"
            sys.exit(
                f"bench_peer: {binary} cannot run the {p} env ({' '.join(precision_args(p))}): {reason}\n"
                f"Build halfcar-env from a tree that has the sim.precision key, or measure --precisions f64."
            )


def bench_rust(binary: str, n: int, seconds: float, precision: str) -> dict[str, float]:
    """bench-ipc's ``local`` row for ``n`` cars: ``seconds`` of steps in one round."""
    cmd = [binary, "bench-ipc", "--local-only", "--json", "--rounds", "1", "--seconds", str(seconds), "--cars", str(n)]
    out = subprocess.run([*cmd, *precision_args(precision)], capture_output=True, text=True, check=True, timeout=600)
    rows = [json.loads(line) for line in out.stdout.splitlines() if line.startswith("{")]
    return next(r for r in rows if r["env"] == "local")


def summarise(rounds: list[tuple[dict, dict, float]]) -> tuple[dict, dict, float, float, float]:
    """The median over the rounds of each side's figures and of the rounds' ratios, and the lowest
    and highest ratio."""
    keys = ("median_us", "p99_us", "car_steps_per_s")
    peer = {k: float(np.median([r[0][k] for r in rounds])) for k in keys}
    rust = {k: float(np.median([r[1][k] for r in rounds])) for k in keys}
    ratios = [r[2] for r in rounds]
    return peer, rust, float(np.median(ratios)), min(ratios), max(ratios)


def progress(it: range, label: str):
    """The rounds, with a one-line progress count on stderr (tqdm-style, without the dependency)."""
    for i in it:
        print(f"\r{label}: round {i + 1}/{len(it)}", end="", file=sys.stderr, flush=True)
        yield i
    print(file=sys.stderr)


def cpu_model() -> str:
    """lscpu's model name (platform's processor string where lscpu is missing)."""
    try:
        out = subprocess.run(["lscpu"], check=False, capture_output=True, text=True, timeout=10).stdout
    except OSError:
        out = ""
    for line in out.splitlines():
        if line.startswith("Model name:"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--cars", default="1,64,4096")
    ap.add_argument("--seconds", type=float, default=4.0, help="seconds of stepping per row and side")
    ap.add_argument("--rounds", type=int, default=8, help="alternating numpy/Rust rounds the seconds are split into")
    ap.add_argument("--precisions", default="f64,f32", help="comma-separated: f64, f32")
    ap.add_argument("--json", action="store_true", help="also print one JSON line per row (stderr)")
    args = ap.parse_args()
    cars = [int(c) for c in args.cars.split(",")]
    precisions = args.precisions.split(",")
    unknown = [p for p in precisions if p not in DTYPES]
    if unknown:
        ap.error(f"--precisions {args.precisions}: {', '.join(unknown)} is not one of {', '.join(DTYPES)}")
    if args.rounds < 1 or not args.seconds / args.rounds >= 0.1:
        ap.error(f"--rounds {args.rounds} with --seconds {args.seconds}: need rounds ≥ 1 of ≥ 0.1 s each")
    binary = find_binary()
    check_binary(binary, precisions)
    rows = []
    per_round = args.seconds / args.rounds
    for p in precisions:
        for n in cars:
            # the two sides alternate in short rounds, so that a change of the machine's speed
            # moves both; each figure is the median over the rounds
            step = numpy_stepper(n, DTYPES[p])
            rounds = []
            for _ in progress(range(args.rounds), f"N = {n} {p}"):
                peer = measure(step, n, per_round)
                rust = bench_rust(binary, n, per_round, p)
                rounds.append((peer, rust, rust["car_steps_per_s"] / peer["car_steps_per_s"]))
            rows.append((n, p, *summarise(rounds)))
    blas = os.environ["OPENBLAS_NUM_THREADS"]
    # the env's threads: RAYON_NUM_THREADS (inherited by bench-ipc) or every CPU
    rust_threads = os.environ.get("RAYON_NUM_THREADS") or str(os.cpu_count())
    print(
        f"\nMachine: {cpu_model()}, {os.cpu_count()} CPUs; Python {platform.python_version()}, numpy {np.__version__} "
        f"(OPENBLAS_NUM_THREADS={blas}); Rust on {rust_threads} thread(s); "
        f"{args.seconds} s per row and side in {args.rounds} alternating rounds, "
        f"each after 200 ms of warm-up; actions all zero; medians over the rounds\n"
    )
    print(
        "| N | precision | numpy peer median µs | p99 µs | car-steps/s | Rust in-process median µs | p99 µs "
        "| car-steps/s | Rust / numpy (rounds' lowest–highest) |"
    )
    print("|---:|---|---:|---:|---:|---:|---:|---:|---:|")
    for n, p, peer, rust, ratio, lo, hi in rows:
        print(
            f"| {n} | {p} | {peer['median_us']:.1f} | {peer['p99_us']:.1f} | {peer['car_steps_per_s']:.3g} "
            f"| {rust['median_us']:.1f} | {rust['p99_us']:.1f} | {rust['car_steps_per_s']:.3g} "
            f"| {ratio:.1f}× ({lo:.1f}–{hi:.1f}) |"
        )
        if args.json:
            row = {"cars": n, "precision": p, "numpy": peer, "rust": rust, "ratio": ratio, "ratio_range": [lo, hi]}
            print(json.dumps(row), file=sys.stderr)
    print()
    for n, p, _peer, _rust, ratio, _lo, _hi in rows:
        if n == TARGET_CARS:
            ok = "PASS" if ratio >= TARGET_RATIO else "MISS"
            aim = "the issue's target" if p == "f32" else "the f32 target, for reference"
            print(f"- {ok}: N = {n} {p}: Rust {ratio:.1f}× the numpy peer ({aim}: ≥ {TARGET_RATIO:.0f}×)")


if __name__ == "__main__":
    main()
