"""The scenario library from Python: list it, drive a gym env through a scenario, benchmark any
callable on it, with the suite score.

Everything is the Rust of the native module (:mod:`halfcar_gym._native`, the trainer's
``scenario`` module): the library (``trainer/scenarios.toml`` compiled in, plus your own files),
the config a scenario runs, the runs themselves, the metrics, the table and the suite score. So a
policy that exists both ways (a baseline, an exported ``policy.bin``) gets the numbers of
``halfcar-train benchmark --scenarios`` to the last digit.

::

    import numpy as np, halfcar_gym
    for s in halfcar_gym.scenarios():
        print(s["name"], s["headline"], s["description"])
    res = halfcar_gym.benchmark(lambda obs: np.zeros((len(obs), 2), np.float32), seeds=8, name="zero")
    print(res.suite_lines)
"""

from __future__ import annotations

import csv as _csv
import inspect
import io
import json
import os
import sys
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ._client import EnvSpec
from .errors import HalfCarError


class ScenarioError(HalfCarError, ValueError):
    """An unknown scenario, a scenario file with a bad key, a bad benchmark argument (the message
    names the scenario, the file and the key)."""


class PolicyError(HalfCarError, RuntimeError):
    """A benchmarked policy raised, or returned actions of the wrong shape, NaN/infinite or outside
    [-1, 1] (the message names the policy, the scenario and the step)."""


def _native() -> Any:
    try:
        from . import _native as n
    except ImportError as e:  # pragma: no cover - a source tree without the built module
        raise HalfCarError(
            "the scenario library needs the package's native module (pip install ./python-client)"
        ) from e
    return n


def _path(p: str | os.PathLike[str] | None) -> str | None:
    return None if p is None else os.path.abspath(os.fspath(p))


def _item(s: str) -> str:
    """A scenario item as the native module takes it: a `.toml` file made absolute (the server and
    the library resolve relative road files against the file's folder)."""
    s = os.fspath(s)
    if isinstance(s, str) and s.endswith(".toml"):
        return os.path.abspath(s)
    return s


def scenarios(scenario_file: str | os.PathLike[str] | None = None) -> list[dict[str, Any]]:
    """The scenario library (built-in, plus the scenarios of ``scenario_file``): one dict per
    scenario with ``name``, ``description``, ``kind`` (``random``/``event``), ``duration``,
    ``warmup``, ``judged_window`` (s), ``headline`` (the metric it is judged on), ``metrics``,
    ``onset``/``onset_time``, ``max_episode_steps``, ``in_suite`` and its suite reference."""
    try:
        return json.loads(_native().scenarios(_path(scenario_file)))
    except ValueError as e:
        raise ScenarioError(str(e)) from None


def suite_info() -> dict[str, Any]:
    """The suite score's frozen definition: ``version``, ``hash``, ``seeds``, ``seed`` and per
    scenario its ``reference`` (controller and headline improvement over passive, %)."""
    return json.loads(_native().suite_info())


def scenario_config(
    scenario: str | os.PathLike[str],
    config: dict[str, Any] | None = None,
    scenario_file: str | os.PathLike[str] | None = None,
) -> tuple[dict[str, Any], dict[str, Any]]:
    """``(config, facts)``: the full config (a dict of TOML sections, what a gym env is opened
    with) that drives ``scenario`` — a library name, or the path of a ``.toml`` file of one
    scenario — with the car and controller of ``config`` (the defaults when ``None``), and the
    facts of its episode (see :func:`scenarios`). Raises :class:`ScenarioError` naming an unknown
    scenario or a bad file's key."""
    if not isinstance(scenario, (str, os.PathLike)):
        raise ScenarioError(f"scenario = {scenario!r}: expected a scenario name or the path of a .toml file")
    try:
        out = json.loads(
            _native().scenario_config(
                _item(os.fspath(scenario)), _path(scenario_file), None if config is None else json.dumps(config)
            )
        )
    except ValueError as e:
        raise ScenarioError(str(e)) from None
    return out["config"], out["scenario"]


class RustPolicy:
    """A trainer policy as a Python callable: a baseline spec (``"skyhook"``,
    ``"lqr@active"``, …) or an exported ``policy.bin``, its forward pass in Rust.
    ``observation`` and ``control_mode`` say what it needs (pass them to :func:`benchmark`)."""

    def __init__(self, spec: str | os.PathLike[str], config: dict[str, Any] | None = None) -> None:
        s = os.fspath(spec)
        if os.path.exists(s):
            s = os.path.abspath(s)
        try:
            self._p = _native().SuitePolicy(s, None if config is None else json.dumps(config))
        except ValueError as e:
            raise ScenarioError(str(e)) from None
        self.observation: str = self._p.observation
        self.control_mode: str = self._p.control_mode
        self.name: str = self._p.name
        self._shape: tuple[int, int] | None = None

    def reset(self, spec: EnvSpec) -> None:
        """Starts an episode on an env of ``spec``."""
        d = {k: getattr(spec, k) for k in EnvSpec.__dataclass_fields__}
        self._p.reset(json.dumps({k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}))
        self._shape = (spec.num_envs, spec.act_dim)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self._shape is None:
            raise PolicyError("RustPolicy: call reset(spec) first (benchmark does)")
        b = self._p.act(np.ascontiguousarray(obs, dtype="<f4").tobytes())
        return np.frombuffer(b, dtype="<f4").reshape(self._shape)


def _arity(fn: Callable[..., Any]) -> int:
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return 1
    n = 0
    for p in sig.parameters.values():
        if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD) and p.default is p.empty:
            n += 1
        elif p.kind == p.VAR_POSITIONAL:
            return 2
    return n


class _Driver:
    """What the native benchmark calls for a Python policy: ``begin`` per scenario, ``act`` per step."""

    def __init__(self, name: str, fn: Callable[..., Any]) -> None:
        if not callable(fn):
            raise ScenarioError(f"policy {name!r}: {fn!r} is not callable (observation batch -> action batch)")
        self.name = name
        self.fn = fn
        self.stateful = _arity(fn) >= 2
        reset = getattr(fn, "reset", None)
        self.reset = reset if callable(reset) else None
        self.scenario = ""
        self.shape = (0, 0)
        self.obs_shape = (0, 0)

    def _where(self, step: int) -> str:
        return f"policy {self.name!r} on scenario {self.scenario!r}, step {step}"

    def begin(self, scenario: str, spec_json: str) -> None:
        spec = EnvSpec.from_json(json.loads(spec_json))
        self.scenario = scenario
        self.shape = (spec.num_envs, spec.act_dim)
        self.obs_shape = (spec.num_envs, spec.obs_dim)
        if self.reset is not None:
            try:
                if _arity(self.reset) >= 1:
                    self.reset(spec)
                else:
                    self.reset()
            except Exception as e:
                raise PolicyError(f"{self._where(0)}: reset raised {e!r}") from e

    def act(self, step: int, obs_b: bytes, starts_b: bytes) -> bytes:
        obs = np.frombuffer(obs_b, dtype="<f4").reshape(self.obs_shape)
        try:
            if self.stateful:
                a = self.fn(obs, np.frombuffer(starts_b, dtype=np.bool_))
            else:
                a = self.fn(obs)
        except Exception as e:
            raise PolicyError(f"{self._where(step)}: the policy raised {e!r}") from e
        try:
            arr = np.asarray(a)
        except Exception as e:
            raise PolicyError(f"{self._where(step)}: returned {type(a).__name__}, not an array") from e
        if arr.shape != self.shape:
            raise PolicyError(
                f"{self._where(step)}: returned actions of shape {arr.shape}: expected {self.shape} "
                "(num_envs, [front, rear]) in [-1, 1]"
            )
        if arr.dtype.kind not in "fiub":
            raise PolicyError(f"{self._where(step)}: returned actions of dtype {arr.dtype}: expected floats")
        a32 = np.ascontiguousarray(arr, dtype="<f4")
        bad = ~np.isfinite(a32)
        if bad.any():
            car = int(np.argwhere(bad)[0][0])
            raise PolicyError(f"{self._where(step)}: action of car {car} is {a32[car].tolist()}: NaN/inf is not an action")
        out = np.abs(a32) > 1.0
        if out.any():
            car = int(np.argwhere(out)[0][0])
            raise PolicyError(
                f"{self._where(step)}: action of car {car} is {a32[car].tolist()}: out of range [-1, 1] (clip it)"
            )
        return a32.tobytes()


_CSV_TEXT = {"policy", "scenario", "headline", "mode"}


@dataclass
class BenchmarkResult:
    """What :func:`benchmark` returns: the table of ``results.csv`` and the suite score."""

    #: One dict per (policy, scenario) with the columns of ``results.csv`` (numbers as floats).
    rows: list[dict[str, Any]]
    #: The suite's verdict (``suite.json``): version, hash, per-scenario scores, per-policy score.
    suite: dict[str, Any]
    #: ``results.csv``'s text.
    csv: str
    #: ``results.md``'s at-a-glance and per-scenario tables (the suite section is ``suite_markdown``).
    markdown: str
    #: One line per policy: the suite score ± its standard error.
    suite_lines: str
    #: Where the files were written (``None``: nowhere).
    out: Path | None = None
    #: Wall time of the runs, s, and car-steps simulated.
    wall_seconds: float = 0.0
    car_steps: int = 0
    #: The policies' names, the reference ``passive`` first.
    policies: list[str] = field(default_factory=list)

    def score(self, policy: str) -> float:
        """A policy's suite score."""
        for p in self.suite["policies"]:
            if p["policy"] == policy:
                return float("nan") if p["score"] is None else float(p["score"])
        raise KeyError(f"no policy {policy!r}: one of {self.policies}")

    def row(self, policy: str, scenario: str) -> dict[str, Any]:
        """The row of one policy on one scenario."""
        for r in self.rows:
            if r["policy"] == policy and r["scenario"] == scenario:
                return r
        raise KeyError(f"no row for policy {policy!r} on scenario {scenario!r}")

    def __str__(self) -> str:
        return self.suite_lines


def _parse_csv(text: str) -> list[dict[str, Any]]:
    rows = []
    for r in _csv.DictReader(io.StringIO(text)):
        d: dict[str, Any] = {}
        for k, v in r.items():
            if k in _CSV_TEXT:
                d[k] = v
            elif k == "cars":
                d[k] = int(v)
            else:
                d[k] = float(v)
        rows.append(d)
    return rows


class _Progress:
    def __init__(self, total: int, enabled: bool) -> None:
        self.bar: Any = None
        self.done = 0
        self.total = total
        self.last = -1
        self.enabled = enabled
        if not enabled:
            return
        try:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, unit="car-step", unit_scale=True, desc="benchmark", leave=False)
        except ImportError:
            self.bar = None

    def __call__(self, k: int) -> None:
        self.done += k
        if self.bar is not None:
            self.bar.update(k)
        elif self.enabled and self.total > 0:
            pct = int(100 * self.done / max(self.total, 1))
            if pct // 10 != self.last // 10:
                self.last = pct
                print(f"benchmark: {pct:3d} % of {self.total} car-steps", file=sys.stderr, flush=True)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def benchmark(
    policy: Any,
    scenarios: str | Iterable[str] = "all",
    seeds: int = 64,
    seed: int = 0,
    *,
    name: str | None = None,
    observation: str | None = None,
    control_mode: str | None = None,
    baselines: Iterable[str] = (),
    config: dict[str, Any] | None = None,
    scenario_file: str | os.PathLike[str] | None = None,
    out: str | os.PathLike[str] | None = None,
    progress: bool = True,
) -> BenchmarkResult:
    """Benchmarks ``policy`` on the scenario library: ``halfcar-train benchmark --scenarios`` for
    a Python callable, the same table, files and suite score.

    Args:
        policy: a callable ``obs -> actions`` (float32 ``(num_envs, obs_dim)`` in,
            ``(num_envs, 2)`` in [-1, 1] out); a stateful one takes ``(obs, episode_start)``
            (a bool array, True where ``obs`` starts an episode) and may have ``reset(spec)``,
            called with the env's :class:`~halfcar_gym.EnvSpec` before each scenario. Or a
            trainer spec string (``"skyhook"``, a ``policy.bin`` path), or a dict ``name ->``
            either of those, to benchmark several at once.
        scenarios: ``"all"``, a name, a ``.toml`` file of your own, or a list of these.
        seeds: cars (roads, common to every policy) per random scenario; a deterministic one is
            one car.
        seed: reset seed: car ``s`` runs road stream ``seed + s``.
        name: the label of a single callable (default: its ``__name__``).
        observation, control_mode: what the callables read and mean (defaults: the config's,
            ``sensors`` and ``active``); a :class:`RustPolicy`'s own when not given.
        baselines: trainer specs run beside it (``passive`` always is: it is the reference).
        config: car and controller settings (TOML sections as dicts; default: the defaults, which
            the suite score is frozen with).
        scenario_file: a ``.toml`` file whose scenarios are added to the library.
        out: a folder for ``results.csv``, ``results.md``, ``suite.csv``, ``suite.json``,
            ``improvement.png``/``.svg`` and ``report.html`` (written only once every run
            finished; each file atomically). ``None``: nothing is written.
        progress: a progress bar (tqdm when installed, else a line per 10 %).

    Raises:
        ScenarioError: an unknown scenario, a bad file or argument.
        PolicyError: the policy raised or returned bad actions (the scenario and the step named).
    """
    if isinstance(seeds, bool) or not isinstance(seeds, (int, np.integer)) or seeds < 1:
        raise ScenarioError(f"seeds = {seeds!r} is out of range: an integer >= 1")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ScenarioError(f"seed = {seed!r} is out of range: an integer >= 0")
    items = [scenarios] if isinstance(scenarios, (str, os.PathLike)) else list(scenarios)
    items = [_item(os.fspath(s)) for s in items]
    if isinstance(policy, Mapping):
        named = list(policy.items())
    else:
        label = name or getattr(policy, "__name__", None) or type(policy).__name__
        named = [(str(policy) if isinstance(policy, (str, os.PathLike)) else label, policy)]
    named += [(b, b) for b in baselines]
    entries = []
    for label, p in named:
        if isinstance(p, (str, os.PathLike)):
            s = os.fspath(p)
            entries.append((str(label), os.path.abspath(s) if os.path.exists(s) else s, None, None, None))
        else:
            obs = observation or getattr(p, "observation", None)
            mode = control_mode or getattr(p, "control_mode", None)
            entries.append((str(label), None, _Driver(str(label), p), obs, mode))
    cfg_json = None if config is None else json.dumps(config)
    n = _native()
    # the car-steps to run, for the progress bar
    try:
        lib = {s["name"]: s for s in json.loads(n.scenarios(_path(scenario_file)))}
    except ValueError as e:
        raise ScenarioError(str(e)) from None
    policies_run = 1 + len([e for e in entries if e[1] != "passive"])
    total = 0
    if progress:
        for it in items:
            chosen = list(lib.values()) if it == "all" else [lib[it]] if it in lib else []
            for s in chosen:
                total += int(s["max_episode_steps"]) * (1 if s["deterministic"] else int(seeds))
        total *= policies_run
    bar = _Progress(total, progress)
    try:
        raw = n.run_benchmark(entries, items, _path(scenario_file), int(seeds), int(seed), cfg_json, _path(out), bar)
    except ValueError as e:
        raise ScenarioError(str(e)) from None
    finally:
        bar.close()
    r = json.loads(raw)
    names = ["passive"] + [e[0] for e in entries if e[0] != "passive"]
    return BenchmarkResult(
        rows=_parse_csv(r["csv"]),
        suite=r["suite"],
        csv=r["csv"],
        markdown=r["markdown"],
        suite_lines=r["suite_lines"],
        out=None if out is None else Path(out),
        wall_seconds=float(r["wall_seconds"]),
        car_steps=int(r["car_steps"]),
        policies=names,
    )


__all__ = [
    "BenchmarkResult",
    "PolicyError",
    "RustPolicy",
    "ScenarioError",
    "benchmark",
    "scenario_config",
    "scenarios",
    "suite_info",
]
