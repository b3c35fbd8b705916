"""A private ``halfcar-train worker`` process and its client: the Rust evaluator a Ray actor owns
(:class:`NativeWorker`, the actor's body; :class:`RustWorker`, the process and its client).

The worker evaluates individuals with the code ``halfcar-train train`` runs in-process
(``trainer/src/worker.rs`` documents the requests), so a J̄ from here is the in-process one to the
bit. Requests travel over iceoryx2 (``halfcar/NAME/worker/rpc``, a request-response service of
bytes): one JSON line, ``\\n``, then little-endian float64 genes; answers the same way with J
values. Every wait has a deadline and checks that the worker process still runs.

The process never outlives its owner: :class:`~halfcar_gym._server.EmbeddedServer`'s machinery
starts it (SIGTERM on the owner's death via ``PR_SET_PDEATHSIG``, stop on ``close`` and at exit),
and the worker itself exits when its parent pid changes.
"""

from __future__ import annotations

import ctypes
import json
import os
import time
from collections.abc import Sequence
from typing import Any

import iceoryx2 as iox2
import numpy as np

from ._server import EmbeddedServer, unique_name, worker_command
from .errors import HalfCarError, HalfCarTimeoutError, ServerGoneError
from .scoring import effective_config

iox2.set_log_level_from_env_or(iox2.LogLevel.Error)

#: longest single blocking wait; the worker's liveness is checked between two
MAX_BLOCK_S = 0.1


class WorkerError(HalfCarError):
    """The worker refused a request (its message names the field)."""



class RustWorker:
    """A ``halfcar-train worker --threads THREADS`` child and an iceoryx2 client of it.

    Args:
        binary: path of a ``halfcar-train`` executable (default: ``HALFCAR_TRAIN_BIN``, else the
            package's native module, :func:`~halfcar_gym._server.worker_command`).
        threads: evaluation threads of the worker (the CPUs the caller may use).
        timeout: seconds one request may take before :class:`HalfCarTimeoutError`.
    """

    def __init__(self, binary: str | None = None, threads: int = 1, timeout: float = 600.0) -> None:
        self.threads = max(int(threads), 1)
        self.timeout = timeout
        self.name = unique_name("pyenv")
        self.proc = EmbeddedServer(
            1,
            prefix=worker_command(binary),
            name=self.name,
            command=("worker", "--name", self.name, "--threads", str(self.threads)),
        )
        self.pid = self.proc.pid
        try:
            self._connect()
        except BaseException:
            self.proc.stop()
            raise

    def _connect(self) -> None:
        node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(f"halfcar-py-{os.getpid()}"))
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        self._node = node
        base = f"halfcar/{self.name}/worker"
        try:
            self._svc = (
                node.service_builder(iox2.ServiceName.new(f"{base}/rpc"))
                .request_response(iox2.Slice[ctypes.c_uint8], iox2.Slice[ctypes.c_uint8])
                .open()
            )
            self._client = (
                self._svc.client_builder()
                .initial_max_slice_len(1 << 16)
                .allocation_strategy(iox2.AllocationStrategy.PowerOfTwo)
                .create()
            )
            self._wake = node.service_builder(iox2.ServiceName.new(f"{base}/wake")).event().open()
            self._notifier = self._wake.notifier_builder().create()
            self._done = node.service_builder(iox2.ServiceName.new(f"{base}/done")).event().open()
            self._listener = self._done.listener_builder().create()
        except Exception as e:  # iceoryx2 errors
            raise HalfCarError(f"cannot connect to worker `{self.name}` (pid {self.pid}): {e!r}") from e

    def alive(self) -> bool:
        return self.proc.alive()

    def call(self, header: dict[str, Any], payload: np.ndarray | None = None) -> tuple[dict[str, Any], np.ndarray]:
        """Sends one request; returns the answer's JSON and its float64 values."""
        text = json.dumps(header, separators=(",", ":")).encode() + b"\n"
        body = b"" if payload is None else np.ascontiguousarray(payload, dtype="<f8").tobytes()
        n = len(text) + len(body)
        what = f"worker `{self.name}` (pid {self.pid}) answering {header.get('op')!r}"
        if not self.alive():
            raise ServerGoneError(f"{what}: the worker process is gone")
        try:
            r = self._client.loan_slice_uninit(n)
            ctypes.memmove(r.payload_ptr, text, len(text))
            if body:
                ctypes.memmove(r.payload_ptr + len(text), body, len(body))
            pending = r.assume_init().send()
            self._notifier.notify()
        except Exception as e:  # iceoryx2 errors
            raise HalfCarError(f"sending a request to {what}: {e!r}") from e
        deadline = time.monotonic() + self.timeout
        try:
            while True:
                resp = pending.receive()
                if resp is not None:
                    k = resp.header.number_of_elements
                    data = ctypes.string_at(resp.payload_ptr, k)
                    resp.delete()
                    break
                now = time.monotonic()
                if now >= deadline:
                    raise HalfCarTimeoutError(f"timed out after {self.timeout} s waiting for {what}")
                if not self.alive():
                    raise ServerGoneError(f"{what}: the worker process died before answering")
                wait = max(min(MAX_BLOCK_S, deadline - now), 1e-5)
                try:
                    self._listener.timed_wait(iox2.Duration.from_nanos(int(wait * 1e9)))
                except Exception:  # noqa: BLE001 - an interrupted wait: poll again
                    pass
        finally:
            pending.delete()
        nl = data.index(b"\n")
        reply = json.loads(data[:nl])
        if reply.get("ok") is not True:
            raise WorkerError(f"worker `{self.name}`: {reply.get('error', reply)}")
        return reply, np.frombuffer(data[nl + 1 :], dtype="<f8").copy()

    def close(self) -> None:
        for attr in ("_client", "_listener", "_notifier"):
            obj = getattr(self, attr, None)
            if obj is not None:
                try:
                    obj.delete()
                except Exception:  # noqa: BLE001
                    pass
                setattr(self, attr, None)
        self.proc.stop()


#: bytes per part of a generation's genes sent to a Ray actor: below Ray's inline limit for one
#: argument (100 KiB, ``max_direct_call_object_size``), so the genes ride in the task itself
#: instead of the object store (2 actors × 256 individuals: 2.7 instead of 4.5 ms per call)
PACK_BYTES = 96 * 1024


def pack_genes(genes: np.ndarray) -> tuple[int, list[bytes]]:
    """``(columns, parts)``: the float64 rows of the 2-D ``genes`` as little-endian bytes in parts
    of at most :data:`PACK_BYTES` (exact: the same bits arrive)."""
    g = np.ascontiguousarray(genes, dtype="<f8")
    if g.ndim != 2 or g.shape[1] == 0:
        raise ValueError(f"genes of shape {g.shape}: expected (individuals, genes) with genes ≥ 1")
    raw = g.tobytes()
    return g.shape[1], [raw[k : k + PACK_BYTES] for k in range(0, len(raw), PACK_BYTES)]


def unpack_genes(cols: int, parts: Sequence[bytes]) -> np.ndarray:
    """The inverse of :func:`pack_genes`."""
    return np.frombuffer(b"".join(parts), dtype="<f8").astype(np.float64).reshape(-1, cols)


class NativeWorker:
    """Evaluation by a private ``halfcar-train worker`` process (:class:`halfcar_gym._worker.RustWorker`):
    the body of a Ray actor of :class:`halfcar_gym.distributed.RayBackend`, and the evaluator of
    ``train_ray --address local``. The episodes run in Rust with the in-process trainer's code
    (``eval::evaluate_genes``), so this process only ships genes and receives J values.

    ``threads``: the worker's evaluation threads (default: the CPUs Ray assigned to this actor,
    else 1). ``binary``: a ``halfcar-env`` executable for :meth:`config` (default: the native
    module); ``train_binary``: a ``halfcar-train`` executable (default: ``HALFCAR_TRAIN_BIN``, else
    the native module's worker).
    """

    def __init__(
        self,
        binary: str | None = None,
        train_binary: str | None = None,
        threads: int | None = None,
        call_timeout: float = 600.0,
    ) -> None:
        self.binary = binary
        self.train_binary = train_binary
        self.threads = threads if threads is not None else _assigned_cpus()
        self.call_timeout = call_timeout
        self.worker: Any = None

    def pid(self) -> int:
        """This worker's process id."""
        return os.getpid()

    def server_pids(self) -> list[int]:
        """The pid of this actor's ``halfcar-train worker`` (empty before the first call)."""
        return [] if self.worker is None else [self.worker.pid]

    def _retry(self, fn: Any) -> Any:
        """Runs ``fn(worker)``; when the worker died meanwhile, starts a new one and runs it again
        (an evaluation starts every episode from a reset, so the result is the same)."""
        for attempt in range(3):
            if self.worker is None:
                self.worker = RustWorker(self.train_binary, threads=self.threads, timeout=self.call_timeout)
            try:
                return fn(self.worker)
            except (ServerGoneError, HalfCarTimeoutError):
                if attempt == 2:
                    raise
                self.worker.close()
                self.worker = None
        raise AssertionError("unreachable")

    def config(self, config_file: str | None, sets: Sequence[str]) -> dict[str, Any]:
        """The effective config (``halfcar-env config``) of a config file and ``--set`` overrides."""
        return effective_config(config_file, sets, self.binary)

    def spec(self, config: dict[str, Any]) -> dict[str, Any]:
        """The env spec of ``config``, from the Rust worker."""
        return self._retry(lambda w: w.call({"op": "spec", "config": config})[0]["spec"])

    def evaluate(
        self, config: dict[str, Any], arch: str, roads: int, genes: np.ndarray, seed: int, episodes: bool = False
    ) -> tuple[np.ndarray, float]:
        """J̄ of each row of ``genes`` (the networks ``arch``, ``halfcar-train --arch`` form) on
        ``roads`` roads from ``seed`` — with ``episodes`` each individual's ``(J̄, six Table 1 mean
        squares)``, shape ``(n, 7)`` — and the seconds this call took in the actor (the worker's
        evaluation plus the request's round trip)."""
        t0 = time.perf_counter()
        genes = np.asarray(genes, dtype=np.float64)
        head = {
            "op": "evaluate",
            "config": config,
            "arch": arch,
            "roads": int(roads),
            "seed": int(seed),
            "individuals": len(genes),
            "episodes": bool(episodes),
        }
        values = self._retry(lambda w: w.call(head, genes)[1])
        return (values.reshape(len(genes), 7) if episodes else values), time.perf_counter() - t0

    def evaluate_packed(
        self, config: dict[str, Any], arch: str, roads: int, seed: int, episodes: bool, cols: int, *parts: bytes
    ) -> tuple[np.ndarray, float]:
        """:meth:`evaluate` with the genes as :func:`pack_genes` parts (how
        :class:`halfcar_gym.distributed.RayBackend` sends them)."""
        return self.evaluate(config, arch, roads, unpack_genes(cols, parts), seed, episodes)

    def heldout(self, config: dict[str, Any], arch: str, genes: np.ndarray, cars: int, seed: int) -> list[float]:
        """Per-car J of one individual's networks on ``cars`` cars from ``seed`` (car i on
        stream seed + i)."""
        head = {"op": "heldout", "config": config, "arch": arch, "cars": int(cars), "seed": int(seed)}
        return self._retry(lambda w: w.call(head, np.asarray(genes, dtype=np.float64))[1]).tolist()

    def worker_threads(self) -> int:
        """The evaluation threads of this actor's worker (starts it if needed)."""
        return int(self._retry(lambda w: w.call({"op": "ping"})[0]["threads"]))

    def bench_cell(
        self, config: dict[str, Any], policy: str, road: str, speed: float, seeds: int, seed: int
    ) -> dict[str, Any]:
        """One cell of a benchmark grid (``bench::run_cell``): the policy's description and mode,
        the metric names and the per-car metrics (row-major), and the worker's seconds."""
        head = {
            "op": "bench_cell",
            "config": config,
            "policy": policy,
            "road": road,
            "speed": float(speed),
            "seeds": int(seeds),
            "seed": int(seed),
        }
        reply, values = self._retry(lambda w: w.call(head))
        return {**reply, "values": values}

    def bench_write(self, head: dict[str, Any], values: np.ndarray) -> None:
        """``bench::write_outputs`` of a grid's collected runs (``results.csv``, ``results.md``, plots)."""
        self._retry(lambda w: w.call({"op": "bench_write", **head}, values))

    def scenario_evaluate(
        self, job: dict[str, Any], arch: str, genes: np.ndarray, seed: int
    ) -> tuple[np.ndarray, float]:
        """The scenario score of each row of ``genes`` for a ``train --scenarios`` run ``job``
        (``config``, ``scenarios``, ``preset``: the worker's ``scenario_evaluate``), shape
        ``(n, 7)`` (the score, then six NaN: :meth:`evaluate`'s episodes), and this call's seconds."""
        t0 = time.perf_counter()
        genes = np.asarray(genes, dtype=np.float64)
        head = {"op": "scenario_evaluate", **job, "arch": arch, "seed": int(seed), "individuals": len(genes)}
        values = self._retry(lambda w: w.call(head, genes)[1])
        return values.reshape(len(genes), 7), time.perf_counter() - t0

    def scenario_evaluate_packed(
        self, job: dict[str, Any], arch: str, seed: int, cols: int, *parts: bytes
    ) -> tuple[np.ndarray, float]:
        """:meth:`scenario_evaluate` with the genes as :func:`pack_genes` parts."""
        return self.scenario_evaluate(job, arch, unpack_genes(cols, parts), seed)

    def scenario_spec(self, job: dict[str, Any]) -> dict[str, Any]:
        """The env spec of a ``train --scenarios`` run ``job`` and the car-steps one individual
        drives per evaluation (``spec``, ``car_steps``)."""
        return self._retry(lambda w: w.call({"op": "scenario_spec", **job})[0])

    def scenario_plan(self, grid: dict[str, Any]) -> dict[str, Any]:
        """The runs of a ``benchmark --scenarios`` grid (``config``, ``policies``, ``scenarios``,
        ``scenario_file``, ``seeds``, ``seed``) in results order, each checked before any
        simulation: ``tasks`` (``policy``, ``scenario``, ``car_steps``), ``car_steps``, ``scenarios``."""
        return self._retry(lambda w: w.call({"op": "scenario_plan", **grid})[0])

    def scenario_run(self, grid: dict[str, Any], policy: str, scenario: str) -> dict[str, Any]:
        """One (policy, scenario) run of a grid (``scenario::run``): the policy's description and
        mode, the metric names, whether settling times follow, the car-steps, the worker's
        seconds, and ``values`` (per-car metrics row-major, then the settling times)."""
        head = {"op": "scenario_run", **grid, "policy": policy, "scenario": scenario}
        reply, values = self._retry(lambda w: w.call(head))
        return {**reply, "values": values}

    def scenario_run_many(self, grid: dict[str, Any], pairs: Sequence[Sequence[str]]) -> list[dict[str, Any]]:
        """:meth:`scenario_run` of each ``(policy, scenario)`` of ``pairs``, in order (a bundle of
        short runs in one Ray call)."""
        return [self.scenario_run(grid, p, s) for p, s in pairs]

    def scenario_write(self, head: dict[str, Any], values: np.ndarray) -> dict[str, Any]:
        """``scenario::grid::write_outputs`` of a grid's collected runs; answers ``suite`` (the
        suite score's lines as ``halfcar-train benchmark --scenarios`` prints them) and ``rows``."""
        return self._retry(lambda w: w.call({"op": "scenario_write", **head}, values))[0]

    def close(self) -> None:
        """Stops the Rust worker process."""
        if self.worker is not None:
            self.worker.close()
            self.worker = None


def _assigned_cpus() -> int:
    """The CPUs Ray assigned to the calling actor (rounded, at least 1); 1 outside Ray."""
    try:
        import ray

        if ray.is_initialized():
            cpus = ray.get_runtime_context().get_assigned_resources().get("CPU", 1.0)
            return max(int(round(cpus)), 1)
    except Exception:  # noqa: BLE001 - no Ray, or not in an actor
        pass
    return 1
