"""The benchmark grid on a Ray cluster: ``python -m halfcar_gym.benchmark_ray --address auto ...``.

The grid of ``halfcar-train benchmark`` (policies × road classes × speeds, ``--seeds`` cars per
cell on common roads, ``passive`` always included as the reference) with its cells spread over
Ray actors. Each actor owns a ``halfcar-train worker`` that runs a cell with the function the
in-process grid runs (``bench::run_cell``); the driver collects the per-car metrics and has its
own worker write them with ``bench::write_outputs``, so ``results.csv`` is the in-process one, to
the byte (``results.md`` differs only in the wall time and thread count it reports).

With ``--scenarios all|NAME,…|FILE.toml`` (and ``--scenario-file F``) the grid is
``halfcar-train benchmark --scenarios``'s: policies × scenarios × seeds. A local worker first
plans it (``scenario::grid::tasks``: every (policy, scenario) pair checked before any
simulation, errors naming both); the runs then go to the actors dynamically, longest first and
each next one to the first free actor, since the scenarios differ in length several-fold; each is
``scenario::run``, the in-process grid's function. The local worker writes the collected runs
with ``scenario::grid::write_outputs``, so ``results.csv``, ``suite.csv``, ``suite.json`` and
the plots are the in-process ones to the byte (``results.md`` and ``report.html`` differ only
in the wall time, car-steps/s and thread count they report), and the suite score printed on
stdout is the CLI's. Nothing is written unless every run finished.

Policy files given as policies, and scenario files, must exist at the same path on every node.
``--address local`` runs the cells one after another on one local worker, without Ray.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .errors import HalfCarError
from ._worker import NativeWorker
from .scoring import effective_config
from .suite import _Progress


def policies_run(policies: Sequence[str]) -> list[str]:
    """``policies`` with ``passive`` first when it is not listed (``bench::Grid::policies_run``)."""
    p = [s.strip() for s in policies if s.strip()]
    if not any(s == "passive" for s in p):
        p.insert(0, "passive")
    return p


def run(
    cells_on: Any,
    config: dict[str, Any],
    policies: Sequence[str],
    roads: Sequence[str],
    speeds: Sequence[float],
    seeds: int,
    seed: int,
    out: Path,
    threads: int,
) -> dict[str, Any]:
    """Runs every cell with ``cells_on(tasks) -> [cell answer]`` and writes ``out``; returns the
    wall seconds and the number of cells."""
    pols = policies_run(policies)
    tasks = [(p, r, float(v)) for p in pols for r in roads for v in speeds]
    t0 = time.perf_counter()
    answers = cells_on(tasks)
    wall = time.perf_counter() - t0
    runs = [
        {
            "policy": p,
            "description": a["description"],
            "mode": a["mode"],
            "road": r,
            "speed": v,
            "names": a["names"],
        }
        for (p, r, v), a in zip(tasks, answers)
    ]
    head = {
        "config": config,
        "policies": [s.strip() for s in policies if s.strip()],
        "roads": list(roads),
        "speeds": [float(v) for v in speeds],
        "seeds": int(seeds),
        "seed": int(seed),
        "runs": runs,
        "wall_seconds": wall,
        "threads": int(threads),
        "out": str(out.resolve()),
    }
    writer = NativeWorker()
    try:
        writer.bench_write(head, np.concatenate([np.asarray(a["values"], dtype=np.float64) for a in answers]))
    finally:
        writer.close()
    return {"wall_s": wall, "cells": len(tasks)}


def scenario_grid(
    config: dict[str, Any],
    policies: Sequence[str],
    scenarios: Sequence[str],
    scenario_file: str | None,
    seeds: int,
    seed: int,
) -> dict[str, Any]:
    """The fields of a ``benchmark --scenarios`` grid the worker's ``scenario_*`` requests take
    (scenario files made absolute, so that every node's worker reads the same file)."""
    items = [i.strip() for i in scenarios if i.strip()]
    items = [str(Path(i).resolve()) if i.endswith(".toml") else i for i in items]
    return {
        "config": config,
        "policies": list(policies),
        "scenarios": items,
        "scenario_file": None if scenario_file is None else str(Path(scenario_file).resolve()),
        "seeds": int(seeds),
        "seed": int(seed),
    }


def run_scenarios(
    runs_on: Any,
    grid: dict[str, Any],
    out: Path,
    threads: int,
    writer: NativeWorker | None = None,
    progress: bool = False,
) -> dict[str, Any]:
    """Plans ``grid`` (:func:`scenario_grid`) on a local worker, runs its tasks with
    ``runs_on(tasks, on_done) -> [scenario_run answer]`` (in task order; ``on_done(car_steps)``
    after each run advances the progress bar shown with ``progress``) and writes ``out`` with
    ``scenario::grid::write_outputs``; returns the wall seconds of the runs, the number of runs,
    their car-steps and the suite score's lines (what ``halfcar-train benchmark --scenarios``
    prints)."""
    own = writer is None
    w = NativeWorker() if writer is None else writer
    try:
        plan = w.scenario_plan(grid)
        tasks = plan["tasks"]
        bar = _Progress(int(plan["car_steps"]), progress)
        t0 = time.perf_counter()
        try:
            answers = runs_on(tasks, bar)
        finally:
            bar.close()
        wall = time.perf_counter() - t0
        runs = [
            {
                "policy": t["policy"],
                "scenario": t["scenario"],
                "description": a["description"],
                "mode": a["mode"],
                "names": a["names"],
                "settling": a["settling"],
                "car_steps": a["car_steps"],
            }
            for t, a in zip(tasks, answers)
        ]
        head = {**grid, "runs": runs, "wall_seconds": wall, "threads": int(threads), "out": str(out.resolve())}
        values = np.concatenate([np.asarray(a["values"], dtype=np.float64) for a in answers])
        written = w.scenario_write(head, values)
    finally:
        if own:
            w.close()
    return {"wall_s": wall, "runs": len(tasks), "car_steps": int(plan["car_steps"]), "suite": written["suite"]}


def main(argv: Sequence[str] | None = None) -> int:
    """The command line ``python -m halfcar_gym.benchmark_ray``; returns the exit status."""
    ap = argparse.ArgumentParser(
        prog="python -m halfcar_gym.benchmark_ray",
        description="A policy x road x speed x seed grid with its cells spread over Ray actors "
        "(the same options and results.csv as `halfcar-train benchmark`).",
    )
    ap.add_argument("--address", default="auto", help="Ray cluster address (`auto`, or `local`: no Ray)")
    ap.add_argument("--actors", type=int, help="Ray actors, one worker each (default: the cluster's CPUs)")
    ap.add_argument("--policies", default="passive,skyhook,lqr,clipped-lqr", help="comma-separated policies")
    ap.add_argument("--roads", help="comma-separated ISO 8608 road classes (default A,B,C,D)")
    ap.add_argument("--speeds", help="comma-separated speeds, m/s (default 10,20,30)")
    ap.add_argument(
        "--scenarios",
        help="comma-separated scenarios instead of --roads/--speeds: names of the library, `all`, or FILE.toml",
    )
    ap.add_argument("--scenario-file", help="a TOML file of scenarios added to the library")
    ap.add_argument("--seeds", type=int, default=64, help="cars (independent roads) per cell")
    ap.add_argument("--seed", type=int, default=0, help="reset seed (car s of every cell uses stream seed + s)")
    ap.add_argument("--out", type=Path, default=Path("benchmark"), help="output directory")
    ap.add_argument("--config", help="TOML config file")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override, repeatable")
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds the grid may take")
    ap.add_argument("--quiet", action="store_true", help="no progress bar (--scenarios)")
    a = ap.parse_args(argv)
    if a.scenarios is not None or a.scenario_file is not None:
        if a.roads is not None or a.speeds is not None:
            ap.error("--scenarios cannot be used with --roads or --speeds")
        return _main_scenarios(a)
    roads = [r.strip() for r in (a.roads or "A,B,C,D").split(",") if r.strip()]
    try:
        speeds = [float(v) for v in (a.speeds or "10,20,30").split(",") if v.strip()]
    except ValueError as e:
        ap.error(f"--speeds: {e}")
    for v in speeds:
        if not (0.0 < v <= 100.0):
            ap.error(f"--speeds: {v} is out of range: a speed > 0 and <= 100 m/s")
    if a.seeds < 1 or not roads or not speeds or not policies_run(a.policies.split(",")):
        ap.error("the grid is empty: give at least one policy, road, speed and seed")
    started_ray = False
    try:
        config = effective_config(a.config, a.set)
        if a.address == "local":
            w = NativeWorker()

            def cells_on(tasks: list[tuple[str, str, float]]) -> list[dict[str, Any]]:
                return [w.bench_cell(config, p, r, v, a.seeds, a.seed) for p, r, v in tasks]

            try:
                s = run(cells_on, config, a.policies.split(","), roads, speeds, a.seeds, a.seed, a.out, 1)
            finally:
                w.close()
        else:
            from .distributed import RayBackend, init_ray

            init_ray(a.address)
            started_ray = True
            backend = RayBackend(a.actors, timeout=a.timeout)
            try:
                s = run(
                    lambda tasks: backend.bench_cells_with(config, a.seeds, a.seed, tasks),
                    config,
                    a.policies.split(","),
                    roads,
                    speeds,
                    a.seeds,
                    a.seed,
                    a.out,
                    len(backend.actors),
                )
            finally:
                backend.close()
        print(
            f"{s['cells']} runs on {'1 local worker' if a.address == 'local' else 'Ray'}: {s['wall_s']:.2f} s wall; "
            f"wrote {a.out / 'results.csv'}, results.md, j_vs_speed.png, j_vs_speed.svg",
            file=sys.stderr,
        )
    except (HalfCarError, ValueError, ConnectionError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    finally:
        if started_ray:
            import ray

            ray.shutdown()
    return 0


def _main_scenarios(a: argparse.Namespace) -> int:
    """``--scenarios``: the grid of ``halfcar-train benchmark --scenarios`` (see the module docs)."""
    started_ray = False
    try:
        config = effective_config(a.config, a.set)
        grid = scenario_grid(
            config, a.policies.split(","), (a.scenarios or "all").split(","), a.scenario_file, a.seeds, a.seed
        )
        w = NativeWorker()
        try:
            # planned (every policy on every scenario checked) before Ray or any simulation starts
            w.scenario_plan(grid)
            if a.address == "local":

                def runs_on(tasks: list[dict[str, Any]], on_done: Any) -> list[dict[str, Any]]:
                    out = []
                    for t in tasks:
                        out.append(w.scenario_run(grid, t["policy"], t["scenario"]))
                        on_done(int(t["car_steps"]))
                    return out

                s = run_scenarios(runs_on, grid, a.out, 1, writer=w, progress=not a.quiet)
            else:
                from .distributed import RayBackend, init_ray

                init_ray(a.address)
                started_ray = True
                backend = RayBackend(a.actors, timeout=a.timeout)
                try:
                    s = run_scenarios(
                        lambda tasks, on_done: backend.scenario_runs(grid, tasks, on_done),
                        grid,
                        a.out,
                        len(backend.actors),
                        writer=w,
                        progress=not a.quiet,
                    )
                finally:
                    backend.close()
        finally:
            w.close()
        print(s["suite"], end="", flush=True)
        print(
            f"{s['runs']} runs on {'1 local worker' if a.address == 'local' else 'Ray'}: {s['wall_s']:.2f} s wall, "
            f"{s['car_steps']} car-steps, {s['car_steps'] / s['wall_s'] / 1e6:.1f} M car-steps/s; wrote "
            f"{a.out / 'results.csv'}, results.md, suite.csv, suite.json, improvement.png/.svg, report.html",
            file=sys.stderr,
        )
    except (HalfCarError, ValueError, ConnectionError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    finally:
        if started_ray:
            import ray

            ray.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
