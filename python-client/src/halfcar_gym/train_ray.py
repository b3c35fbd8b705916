"""Neuroevolution on a Ray cluster: ``python -m halfcar_gym.train_ray --address auto [OPTIONS]``.

The driver runs the Rust trainer itself — ``halfcar-train train`` in this process
(``halfcar_gym._native.train``): the search (``--algo ga|cmaes|snes|pgpe``), presets, seeds,
fitness, finalists, ``log.csv``, ``checkpoint.bin`` and ``--resume``, the held-out scores,
``policy.bin`` and the report — and Ray only evaluates: each generation's genes go to the
Ray actors (:class:`halfcar_gym.distributed.RayBackend`), each of which hands its chunk to its
own ``halfcar-train worker``, the trainer's evaluation code. So a run here and ``halfcar-train
train`` with the same options write the same folder (every file but the wall times), and a run
killed at any point continues with ``--resume DIR`` (here or in ``halfcar-train train``).

Every option but the Ray ones below is ``halfcar-train train``'s (``--preset``, ``--config``,
``--set``, ``--seed``, ``--population``, ``--generations``, ``--roads``, ``--train-duration``,
``--arch``, ``--fitness``, ``--algo``, ``--no-report``, ``-q``, …). Beside the trainer's files
the folder gets ``ray.csv``: per evaluation call the wall seconds, the slowest actor's seconds,
Ray's overhead and car-steps/s.

``--scenarios NAME[:W],…`` (and ``--scenario-file``) trains on a weighted mix of scenarios as
``halfcar-train train --scenarios`` does: each actor builds the run's scenario evaluator (the
worker's ``scenario_evaluate``) and scores its chunk against the passive car re-run on the same
roads, so the run is the in-process one to the bit; the champion's held-out scenario benchmark
(``OUT/scenarios/``) runs in the driver.

``--address local`` runs without Ray: one local ``halfcar-train worker`` evaluates (the same
path through the callback, one process).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import _native
from ._worker import NativeWorker
from .errors import HalfCarError

RAY_LOG_HEADER = "call,wall_s,slowest_actor_s,ray_overhead_s,car_steps_per_s"


class LocalBackend:
    """One local ``halfcar-train worker`` as the evaluator (``--address local``), with
    :class:`~halfcar_gym.distributed.RayBackend`'s ``evaluate`` and ``timings``."""

    def __init__(self, threads: int | None = None, train_binary: str | None = None, timeout: float = 600.0) -> None:
        self.worker = NativeWorker(None, train_binary, threads=threads or os.cpu_count() or 1, call_timeout=timeout)
        self.timings: list[tuple[float, float, int]] = []

    def spec(self, config: dict[str, Any]) -> dict[str, Any]:
        """The env spec of ``config``."""
        return self.worker.spec(config)

    def evaluate(
        self, config: dict[str, Any], arch: str, roads: int, genes: np.ndarray, seed: int, episodes: bool = False
    ) -> np.ndarray:
        """As :meth:`halfcar_gym.distributed.RayBackend.evaluate`, on the one worker."""
        t0 = time.perf_counter()
        v, s = self.worker.evaluate(config, arch, roads, genes, seed, episodes)
        self.timings.append((time.perf_counter() - t0, s, len(genes) * roads))
        return v

    def scenario_spec(self, job: dict[str, Any]) -> dict[str, Any]:
        """The env spec and car-steps per individual of a ``--scenarios`` run."""
        return self.worker.scenario_spec(job)

    def scenario_evaluate(self, job: dict[str, Any], arch: str, genes: np.ndarray, seed: int) -> np.ndarray:
        """As :meth:`halfcar_gym.distributed.RayBackend.scenario_evaluate`, on the one worker."""
        t0 = time.perf_counter()
        v, s = self.worker.scenario_evaluate(job, arch, genes, seed)
        self.timings.append((time.perf_counter() - t0, s, len(genes)))
        return v

    def close(self) -> None:
        """Stops the worker."""
        self.worker.close()


class Dispatch:
    """The generation evaluator the Rust trainer calls (``_native.train``'s ``evaluate``): the
    genes of a generation to ``backend.evaluate`` (Ray actors, or one local worker), each
    individual's J̄ and Table 1 mean squares back, exact (raw little-endian float64 both ways).
    A ``--scenarios`` run's calls (``{"scenario_training": …}`` in place of the config) go to
    ``backend.scenario_evaluate``: the scenario score back, then six NaN."""

    def __init__(self, backend: Any) -> None:
        self.backend = backend
        self._configs: dict[str, tuple[dict[str, Any], int]] = {}
        #: per call: (wall seconds, slowest actor's seconds, cars, steps per episode)
        self.calls: list[tuple[float, float, int, int]] = []

    def __call__(self, config_json: str, arch: str, roads: int, seed: int, individuals: int, genes: bytes) -> bytes:
        if config_json not in self._configs:
            cfg = json.loads(config_json)
            if "scenario_training" in cfg:
                # steps: the car-steps of one individual (its timing entries count individuals)
                steps = int(self.backend.scenario_spec(cfg["scenario_training"])["car_steps"])
            else:
                steps = int(self.backend.spec(cfg)["max_episode_steps"])
            self._configs[config_json] = (cfg, steps)
        cfg, steps = self._configs[config_json]
        g = np.frombuffer(genes, dtype="<f8").reshape(individuals, -1)
        before = len(getattr(self.backend, "timings", []))
        if "scenario_training" in cfg:
            v = self.backend.scenario_evaluate(cfg["scenario_training"], arch, g, seed)
        else:
            v = self.backend.evaluate(cfg, arch, roads, g, seed, episodes=True)
        timings = getattr(self.backend, "timings", [])
        if len(timings) > before:
            wall, actor, cars = timings[-1]
            self.calls.append((wall, actor, cars, steps))
        return np.ascontiguousarray(v, dtype="<f8").tobytes()

    def write_csv(self, out: Path) -> None:
        """``ray.csv``: per call its wall seconds, the slowest actor's, Ray's overhead, car-steps/s."""
        if not self.calls or not out.is_dir():
            return
        lines = [RAY_LOG_HEADER]
        for i, (wall, actor, cars, steps) in enumerate(self.calls):
            lines.append(f"{i},{wall:.4f},{actor:.4f},{wall - actor:.4f},{cars * steps / wall:.0f}")
        (out / "ray.csv").write_text("\n".join(lines) + "\n")


def train(args: Sequence[str], backend: Any) -> int:
    """``halfcar-train train ARGS`` in this process with ``backend`` (a
    :class:`~halfcar_gym.distributed.RayBackend` or :class:`LocalBackend`) evaluating the
    generations; returns the exit code (0; 1 after an error printed on stderr; 2 for a usage
    error). Writes ``ray.csv`` into ``--out``/``--resume``'s folder when one is named."""
    d = Dispatch(backend)
    try:
        return _native.train(list(args), d)
    finally:
        a = list(args)
        for flag in ("--out", "--resume"):
            if flag in a and a.index(flag) + 1 < len(a):
                d.write_csv(Path(a[a.index(flag) + 1]))


def main(argv: Sequence[str] | None = None) -> int:
    """The command line ``python -m halfcar_gym.train_ray``; returns the exit status."""
    ap = argparse.ArgumentParser(
        prog="python -m halfcar_gym.train_ray",
        add_help=False,
        description="Neuroevolution of a suspension controller: `halfcar-train train` in the driver, the "
        "population evaluated on Ray actors (the same run, output folder and --resume). Every option but these "
        "is halfcar-train train's (listed below).",
    )
    ap.add_argument("-h", "--help", action="store_true", help="show this help and halfcar-train train's options")
    ap.add_argument(
        "--address",
        default="auto",
        help="Ray cluster address (`auto`: the running cluster, else a new local one; `local`: no Ray, one local "
        "halfcar-train worker)",
    )
    ap.add_argument(
        "--actors", type=int, help="Ray actors, one worker each (default: the cluster's CPUs / --cpus-per-actor)"
    )
    ap.add_argument(
        "--cpus-per-actor",
        type=float,
        default=1.0,
        help="CPUs Ray reserves per actor; its Rust worker runs that many threads (default 1)",
    )
    ap.add_argument(
        "--timeout", type=float, default=600.0, help="seconds a generation may take before the driver gives up"
    )
    ap.add_argument(
        "--train-binary",
        help="path of halfcar-train on every node (default: HALFCAR_TRAIN_BIN, else the package's native module)",
    )
    # read here too, to name the default folder (runs/ray-neuro-<preset>-seed<S>) and ray.csv's
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--resume", help=argparse.SUPPRESS)
    ap.add_argument("--preset", default="neuro", help=argparse.SUPPRESS)
    ap.add_argument("--seed", default="0", help=argparse.SUPPRESS)
    a, rest = ap.parse_known_args(argv)
    if a.help:
        ap.print_help()
        print("\nhalfcar-train train's options:\n")
        sys.stdout.flush()
        return _native.train(["--help"])
    if a.resume and a.out:
        ap.error("--resume DIR and --out are exclusive (the run continues in DIR)")
    args = [*rest, "--preset", a.preset, "--seed", a.seed]
    if a.resume:
        args += ["--resume", a.resume]
    else:
        scn = "-scenarios" if any(x == "--scenarios" or x.startswith("--scenarios=") for x in rest) else ""
        args += ["--out", a.out or f"runs/ray-neuro-{a.preset}{scn}-seed{a.seed}"]
    started_ray = False
    backend: Any = None
    try:
        if a.address == "local":
            backend = LocalBackend(train_binary=a.train_binary, timeout=a.timeout)
        else:
            from .distributed import RayBackend, init_ray

            init_ray(a.address)
            started_ray = True
            backend = RayBackend(a.actors, timeout=a.timeout, num_cpus=a.cpus_per_actor, train_binary=a.train_binary)
        return train(args, backend)
    except KeyboardInterrupt:
        print("interrupted: continue the run with --resume DIR (its checkpoint.bin)", file=sys.stderr)
        return 130
    except (HalfCarError, ValueError, ConnectionError) as e:
        print(f"Error: {e}", file=sys.stderr)
        return 1
    finally:
        if backend is not None:
            backend.close()
        if started_ray:
            import ray

            ray.shutdown()


if __name__ == "__main__":
    sys.exit(main())
