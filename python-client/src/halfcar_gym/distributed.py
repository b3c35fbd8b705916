"""Population evaluation on Ray actors (``pip install 'halfcar-gym[ray]'``).

Each actor is a :class:`halfcar_gym._worker.NativeWorker`: it owns a private ``halfcar-train
worker`` process on its node, which evaluates the actor's share of a generation with the Rust
trainer's own evaluation code (``trainer/src/eval.rs``, the function ``halfcar-train train``
calls in-process) on as many threads as Ray gave the actor CPUs. The actor only ships genes to
its worker and J values (or whole episodes: J̄ and the six Table 1 mean squares) back.

A generation is cut into contiguous chunks of individuals, one per actor; every individual drives
the same K roads (common random numbers) wherever it runs, and a car's trajectory does not depend
on its batch, so an individual's J̄ is the same on one actor, on many, or in ``halfcar-train
train``, to the bit. ``python -m halfcar_gym.train_ray`` runs the Rust trainer in the driver
with :meth:`RayBackend.evaluate` as its generation evaluator.

Failures: actors are created with ``max_restarts`` and ``max_task_retries``, so an actor process
killed mid-generation is restarted by Ray and its chunk re-run (an episode starts from a reset,
so the result is the same). An actor whose worker died starts a new one and re-runs the chunk
itself. Every wait of the driver has a deadline (``timeout``) and says what it waited for.
Actors are stateless between calls (each call carries the config, the network and the genes),
so a restarted actor needs no re-configuration.

    import ray
    from halfcar_gym.distributed import RayBackend
    ray.init(address="auto")
    backend = RayBackend(actors=8)
    js = backend.evaluate(train_config, "joint:16", 8, genes, seed)   # J̄ per row of genes
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from .errors import HalfCarError, HalfCarTimeoutError
from ._worker import NativeWorker, pack_genes

try:
    import ray
    import ray.exceptions
except ImportError as e:  # pragma: no cover - exercised without the extra
    raise ImportError("halfcar_gym.distributed needs Ray: pip install 'halfcar-gym[ray]'") from e


#: a scenario run shorter than this fraction of the grid's longest (in car-steps) is bundled with
#: others into one Ray call (:meth:`RayBackend.scenario_runs`)
TINY_RUN = 0.05


def init_ray(address: str) -> None:
    """``ray.init(address)``; with ``auto`` and no cluster running, a new local one on this machine."""
    try:
        ray.init(address=address, log_to_driver=False)
    except ConnectionError:
        if address != "auto":
            raise
        ray.init(log_to_driver=False)


class RayBackend:
    """Evaluation on ``actors`` Ray actors (see the module docs).

    Args:
        actors: number of actors (default: the cluster's CPUs / ``num_cpus``).
        train_binary: path of ``halfcar-train`` on the worker nodes (default: ``HALFCAR_TRAIN_BIN``,
            else the package's native module, which runs the same worker).
        timeout: seconds one call (a generation, a held-out episode) may take before the driver
            gives up with :class:`~halfcar_gym.errors.HalfCarTimeoutError` naming it.
        max_restarts: how often Ray restarts a dead actor and retries its task.
        num_cpus: CPUs reserved per actor; its Rust worker runs that many evaluation threads.
    """

    def __init__(
        self,
        actors: int | None = None,
        *,
        timeout: float = 600.0,
        max_restarts: int = 3,
        num_cpus: float = 1.0,
        train_binary: str | None = None,
    ) -> None:
        if not ray.is_initialized():
            raise HalfCarError(
                "RayBackend needs ray.init(...) first (or run python -m halfcar_gym.train_ray --address ...)"
            )
        n = actors if actors is not None else max(int(ray.cluster_resources().get("CPU", 1) // num_cpus), 1)
        if n < 1:
            raise ValueError(f"actors = {n} is out of range: at least 1")
        self.timeout = timeout
        opts = {"num_cpus": num_cpus, "max_restarts": max_restarts, "max_task_retries": max_restarts}
        cls = ray.remote(**opts)(NativeWorker)
        self.actors = [cls.remote(None, train_binary, call_timeout=timeout) for _ in range(n)]
        #: per :meth:`evaluate`: (wall seconds of the call, slowest actor's own seconds, cars)
        self.timings: list[tuple[float, float, int]] = []

    def _get(self, refs: list[Any], what: str) -> list[Any]:
        try:
            return ray.get(refs, timeout=self.timeout)
        except ray.exceptions.GetTimeoutError:
            for r in refs:
                try:  # best effort: a running actor task may not be interruptible
                    ray.cancel(r)
                except Exception:  # noqa: BLE001
                    pass
            raise HalfCarTimeoutError(
                f"the Ray actors did not finish {what} within {self.timeout} s (RayBackend timeout)"
            ) from None
        except ray.exceptions.RayTaskError as e:
            cause = getattr(e, "cause", None) or e
            raise HalfCarError(f"an actor failed on {what}: {cause}") from cause
        except ray.exceptions.RayActorError as e:
            raise HalfCarError(f"an actor died on {what} and could not be restarted: {e}") from e

    def config(self, config_file: str | None, sets: Sequence[str]) -> dict[str, Any]:
        """The effective config (``halfcar-env config``) of a config file and ``--set`` overrides."""
        return self._get([self.actors[0].config.remote(config_file, list(sets))], "halfcar-env config")[0]

    def spec(self, config: dict[str, Any]) -> dict[str, Any]:
        """The env spec (observation names and scales, dimensions) of ``config``."""
        return self._get([self.actors[0].spec.remote(config)], "opening an env")[0]

    def evaluate(
        self,
        config: dict[str, Any],
        arch: str,
        roads: int,
        genes: np.ndarray,
        seed: int,
        episodes: bool = False,
    ) -> np.ndarray:
        """J̄ per row of ``genes`` (networks ``arch``, ``halfcar-train --arch`` form) on ``roads``
        roads from ``seed`` — with ``episodes`` each row's ``(J̄, six Table 1 mean squares)``,
        shape ``(n, 7)`` — the generation cut into one chunk per actor."""
        t0 = time.perf_counter()
        genes = np.asarray(genes, dtype=np.float64)
        chunks = [c for c in np.array_split(np.arange(len(genes)), len(self.actors)) if len(c)]
        refs = []
        for a, c in zip(self.actors, chunks):
            cols, parts = pack_genes(genes[c])  # inline in the task, not via the object store
            refs.append(a.evaluate_packed.remote(config, arch, roads, int(seed), episodes, cols, *parts))
        parts = self._get(refs, f"a generation of {len(genes)} individuals (roads from seed {seed})")
        self.timings.append((time.perf_counter() - t0, max(s for _, s in parts), len(genes) * roads))
        return np.concatenate([v for v, _ in parts])

    def heldout(self, config: dict[str, Any], arch: str, genes: np.ndarray, cars: int, seed: int) -> list[float]:
        """Per-car J of the network ``genes`` over one full episode on ``cars`` held-out roads from ``seed``."""
        ref = self.actors[0].heldout.remote(config, arch, np.asarray(genes, dtype=np.float64), cars, int(seed))
        return self._get([ref], f"the held-out episode ({cars} cars)")[0]

    def bench_cells_with(
        self, config: dict[str, Any], seeds: int, seed: int, tasks: Sequence[tuple[str, str, float]]
    ) -> list[dict[str, Any]]:
        """Benchmark cells ``(policy, road, speed)`` of ``seeds`` cars from ``seed``, spread
        round-robin over the actors, answers in task order."""
        cfg = ray.put(config)
        refs = [
            self.actors[i % len(self.actors)].bench_cell.remote(cfg, p, r, v, seeds, seed)
            for i, (p, r, v) in enumerate(tasks)
        ]
        return self._get(refs, f"{len(tasks)} benchmark cells of {seeds} cars")

    def scenario_evaluate(self, job: dict[str, Any], arch: str, genes: np.ndarray, seed: int) -> np.ndarray:
        """The scenario score of each row of ``genes`` for a ``train --scenarios`` run ``job``
        (:meth:`halfcar_gym._worker.NativeWorker.scenario_evaluate`), shape ``(n, 7)``, the
        generation cut into one chunk per actor. Each actor re-runs the passive car on the same
        roads, so a chunk's ratios and penalties (and its scores) are the whole generation's."""
        t0 = time.perf_counter()
        genes = np.asarray(genes, dtype=np.float64)
        chunks = [c for c in np.array_split(np.arange(len(genes)), len(self.actors)) if len(c)]
        refs = []
        for a, c in zip(self.actors, chunks):
            cols, parts = pack_genes(genes[c])
            refs.append(a.scenario_evaluate_packed.remote(job, arch, int(seed), cols, *parts))
        parts = self._get(refs, f"a scenario generation of {len(genes)} individuals (roads from seed {seed})")
        self.timings.append((time.perf_counter() - t0, max(s for _, s in parts), len(genes)))
        return np.concatenate([v for v, _ in parts])

    def scenario_spec(self, job: dict[str, Any]) -> dict[str, Any]:
        """:meth:`halfcar_gym._worker.NativeWorker.scenario_spec` on the first actor."""
        return self._get([self.actors[0].scenario_spec.remote(job)], "opening a scenario run's env")[0]

    def scenario_runs(
        self, grid: dict[str, Any], tasks: Sequence[dict[str, Any]], on_done: Any = None, depth: int = 2
    ) -> list[dict[str, Any]]:
        """The (policy, scenario) runs ``tasks`` of a ``benchmark --scenarios`` grid (the
        ``scenario_plan`` answer's, with their ``car_steps``), answers in task order.

        Scheduled dynamically, since the scenarios differ in length several-fold: longest first,
        each next one to the first actor with a free slot (``ray.wait``). Each actor has ``depth``
        calls queued (default 2), so that it starts its next run as soon as one ends instead of
        waiting for the driver's round trip. Runs below :data:`TINY_RUN` of the longest's
        car-steps (the events: one car) take less than Ray's latency and go in
        ``len(actors) × depth`` bundles, one call each, last. ``on_done(car_steps)`` is called as
        each run finishes (a progress bar)."""
        deadline = time.monotonic() + self.timeout
        order = sorted(range(len(tasks)), key=lambda i: -int(tasks[i]["car_steps"]))
        longest = int(tasks[order[0]]["car_steps"]) if order else 0
        big = [[i] for i in order if int(tasks[i]["car_steps"]) >= TINY_RUN * longest]
        small = [i for i in order if int(tasks[i]["car_steps"]) < TINY_RUN * longest]
        nb = min(len(small), len(self.actors) * max(depth, 1))
        bundles = big + [small[k::nb] for k in range(nb)]
        ref = ray.put(grid)
        answers: list[Any] = [None] * len(tasks)
        running: dict[Any, tuple[list[int], Any]] = {}
        free = [a for _ in range(max(depth, 1)) for a in self.actors]
        what = f"{len(tasks)} scenario runs of {grid.get('seeds')} seeds"
        while bundles or running:
            while bundles and free:
                b, a = bundles.pop(0), free.pop(0)
                pairs = [(tasks[i]["policy"], tasks[i]["scenario"]) for i in b]
                running[a.scenario_run_many.remote(ref, pairs)] = (b, a)
            left = deadline - time.monotonic()
            done, _ = ray.wait(list(running), num_returns=1, timeout=max(left, 0.0))
            if not done:
                for r in running:
                    try:
                        ray.cancel(r)
                    except Exception:  # noqa: BLE001
                        pass
                raise HalfCarTimeoutError(
                    f"the Ray actors did not finish {what} within {self.timeout} s (RayBackend timeout)"
                )
            for r in done:
                b, a = running.pop(r)
                names = ", ".join(f"scenario {tasks[i]['scenario']!r} policy {tasks[i]['policy']!r}" for i in b)
                for i, ans in zip(b, self._get([r], names)[0]):
                    answers[i] = ans
                    if on_done is not None:
                        on_done(int(tasks[i]["car_steps"]))
                free.append(a)
        return answers

    def worker_threads(self) -> list[int]:
        """Per actor, its worker's evaluation threads (the CPUs Ray assigned it)."""
        return self._get([a.worker_threads.remote() for a in self.actors], "the workers' thread counts")

    def pids(self) -> list[int]:
        """Process ids of the actors."""
        return self._get([a.pid.remote() for a in self.actors], "the actors' pids")

    def server_pids(self) -> list[list[int]]:
        """Per actor, the process id of its ``halfcar-train worker`` (a list: empty before its first call)."""
        return self._get([a.server_pids.remote() for a in self.actors], "the servers' pids")

    def close(self) -> None:
        """Closes every actor and its worker (best effort: an actor may be gone)."""
        try:
            ray.get([a.close.remote() for a in self.actors], timeout=30)
        except Exception:  # noqa: BLE001 - best effort: the actors may be gone
            pass
        for a in self.actors:
            ray.kill(a)
        self.actors = []
