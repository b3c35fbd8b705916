"""Neuroevolution on Ray (issues 10, 38): ``train_ray`` is the Rust trainer with its generations
evaluated by ``halfcar-train worker``s, and gives ``halfcar-train train``'s run to the bit (log,
champion, scores, ``--algo``, ``--fitness margin``, resume after a kill); a Ray run with 2 actors
equals it too; killed actors and killed workers are recovered with the same result; no wait
hangs; policy files are read and run through the native module."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from halfcar_gym._server import find_train_binary
from halfcar_gym.errors import ConfigError
from halfcar_gym.errors import HalfCarTimeoutError
from halfcar_gym.policy import Policy
from halfcar_gym.scoring import effective_config

# small runs: 8 individuals × 4 roads of 1 s for 3 generations, held-out episodes of 2 s
RUN = ["--generations", "3", "--population", "8", "--roads", "4", "--train-duration", "1.0"]
SETS = ["--set", "sim.duration=2", "--set", "sim.warmup=0.5"]
#: the networks of the default preset on the `sensors` observation (9-16-2)
ARCH, GENES = "joint:16", 9 * 16 + 16 + 16 * 2 + 2


def train_bin() -> str:
    b = find_train_binary()
    if b is None:
        pytest.skip("halfcar-train is not built (cargo build -p halfcar-trainer)")
    return b


def log_without_wall(path: Path) -> list[str]:
    """log.csv without its wall_s column (the search's statistics columns kept)."""
    lines = path.read_text().splitlines()
    w = lines[0].split(",").index("wall_s")
    return [",".join(c for i, c in enumerate(line.split(",")) if i != w) for line in lines]


def train_ray(args: list[str], timeout: float = 600) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "halfcar_gym.train_ray", "--address", "local", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def genes_of(p: Policy) -> list[list[float]]:
    return [n["params"] for n in p.networks]


def same_policy(a: Policy, b: Policy) -> None:
    """The same champion to the bit: networks, weights, held-out J̄ and comparison, metadata."""
    assert [n["layers"] for n in a.networks] == [n["layers"] for n in b.networks]
    assert genes_of(a) == genes_of(b)
    assert (a.heldout_j, a.obs_names, a.obs_scales, a.observation, a.mode, a.trained_by, a.seed, a.name) == (
        b.heldout_j,
        b.obs_names,
        b.obs_scales,
        b.observation,
        b.mode,
        b.trained_by,
        b.seed,
        b.name,
    )
    assert a.scores == b.scores
    assert a.config == b.config


# ------------------------------------------------------------------ train_ray vs halfcar-train train


@pytest.fixture(scope="module")
def rust_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("rust") / "run"
    subprocess.run(
        [train_bin(), "train", *RUN, *SETS, "--out", str(out), "-q", "--no-report"],
        check=True,
        capture_output=True,
        timeout=600,
    )
    return out


@pytest.fixture(scope="module")
def python_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """train_ray without Ray: the Rust trainer in this package's native module, every generation
    sent through the Python callback to a local `halfcar-train worker`."""
    out = tmp_path_factory.mktemp("python") / "run"
    p = train_ray([*RUN, *SETS, "--out", str(out), "-q"])
    assert p.returncode == 0, p.stderr
    assert "SNES neuro (9-16-2)" in p.stdout and "passive" in p.stdout, p.stdout  # the default search
    return out


def test_python_run_equals_halfcar_train_train(rust_run: Path, python_run: Path) -> None:
    """Same seed and settings: the same log.csv (every column but wall_s), the same champion
    weights and the same held-out J̄ and comparison scores, to the bit."""
    assert log_without_wall(python_run / "log.csv") == log_without_wall(rust_run / "log.csv")
    a, b = Policy.load(rust_run), Policy.load(python_run)
    assert [n["layers"] for n in b.networks] == [[9, 16, 2]]
    same_policy(a, b)
    sa, sb = json.loads((rust_run / "policy.json").read_text()), json.loads((python_run / "policy.json").read_text())
    assert sa == sb
    # the generations and the finalists' validation rounds went through the callback
    calls = (python_run / "ray.csv").read_text().splitlines()
    assert calls[0].startswith("call,wall_s,slowest_actor_s") and len(calls) > 1 + 3
    # and the folder has the Rust trainer's report
    assert (python_run / "report" / "report.md").is_file() and (python_run / "report" / "convergence.png").is_file()


def train_both(args: list[str], tmp_path: Path) -> tuple[Policy, Policy]:
    """Runs `halfcar-train train ARGS` and `train_ray --address local ARGS`; asserts the same
    log.csv (but wall_s) and returns both policy files (Rust, Python)."""
    rust, py = tmp_path / "rust", tmp_path / "py"
    subprocess.run([train_bin(), "train", *args, "--out", str(rust)], check=True, capture_output=True, timeout=600)
    p = train_ray([*args, "--out", str(py)])
    assert p.returncode == 0, p.stderr
    assert log_without_wall(py / "log.csv") == log_without_wall(rust / "log.csv")
    return Policy.load(rust), Policy.load(py)


def test_paper_preset_equals_halfcar_train_too(tmp_path: Path) -> None:
    """The paper's binary GA (12-bit genes, single-point crossover, bit flips, roulette, one
    elite) on two 1-10-3-1 networks: same log and champion as the Rust trainer."""
    args = ["--preset", "paper", "--generations", "3", "--population", "10", *SETS, "--no-report", "-q"]
    a, b = train_both(args, tmp_path)
    assert [n["layers"] for n in b.networks] == [[1, 10, 3, 1], [1, 10, 3, 1]]
    assert [n["outputs"] for n in b.networks] == [[0], [1]]
    same_policy(a, b)


@pytest.mark.parametrize("algo", ["cmaes", "snes", "pgpe"])
def test_every_search_algorithm_equals_halfcar_train(algo: str, tmp_path: Path) -> None:
    """`--algo`: the evolution strategies (their centres among the finalists) give the Rust
    trainer's log, with its per-generation step-size columns, and champion."""
    a, b = train_both(["--algo", algo, *RUN, *SETS, "--no-report", "-q"], tmp_path)
    same_policy(a, b)
    assert b.trained_by == f"neuro/neuro/{algo}"


def test_margin_fitness_equals_halfcar_train(tmp_path: Path) -> None:
    """`--fitness margin` needs each individual's six Table 1 mean squares, not J̄ alone: the
    worker answers whole episodes, and the margin against the passive car is the Rust one."""
    a, b = train_both(["--fitness", "margin", *RUN, *SETS, "--no-report", "-q"], tmp_path)
    same_policy(a, b)


def test_policy_files_round_trip_and_run_in_halfcar_train(rust_run: Path, python_run: Path, tmp_path: Path) -> None:
    raw = (rust_run / "policy.bin").read_bytes()
    assert Policy.from_bytes(raw).to_bytes() == raw
    with pytest.raises(ValueError, match="not a halfcar policy file"):
        Policy.from_bytes(raw[:40])
    with pytest.raises(ValueError, match="cannot read policy file"):
        Policy.load(tmp_path / "nothing.bin")
    # a file saved from Python is the file, and halfcar-train evaluate gives its numbers
    Policy.load(python_run).save(tmp_path / "copy.bin")
    assert (tmp_path / "copy.bin").read_bytes() == (python_run / "policy.bin").read_bytes()
    ev = [
        json.loads(
            subprocess.run(
                [train_bin(), "evaluate", "--policy", str(f), "--cars", "8", "--json", *SETS],
                check=True,
                capture_output=True,
                text=True,
                timeout=300,
            ).stdout
        )
        for f in (rust_run / "policy.bin", tmp_path / "copy.bin")
    ]
    assert ev[0] == ev[1]


def test_a_python_written_sb3_style_policy_is_checked_and_runs(tmp_path: Path) -> None:
    """Policy.from_net: a bad shape is refused naming the field; a linear network acts as its
    matrix (exact for small integers in float32, then clipped to [-1, 1])."""
    cfg = effective_config(None, ['observation="full"'])
    names, scales = [f"x{i}" for i in range(12)], [1.0] * 12
    w = np.zeros((2, 12), np.float32)
    w[0, 0], w[1, 3] = 0.5, -2.0
    kw = dict(name="lin", observation="full", mode="active", obs_names=names, obs_scales=scales, hidden="bipolar",
              output="linear", outputs=(0, 1), config=cfg, trained_by="test/x", seed=3, heldout_j=1.0)
    with pytest.raises(ValueError, match="params: 5 values for a 12-2 network"):
        Policy.from_net(layers=[12, 2], params=np.zeros(5), **kw)
    with pytest.raises(ValueError, match="mode"):
        Policy.from_net(layers=[12, 2], params=np.zeros(26), **{**kw, "mode": "fast"})
    p = Policy.from_net(layers=[12, 2], params=np.concatenate([w.ravel(), [0.25, 0.0]]), **kw)
    obs = np.zeros((3, 12), np.float32)
    obs[:, 0], obs[:, 3] = [1.0, 2.0, -4.0], [0.125, 1.0, 0.0]
    assert p.act(obs).tolist() == [[0.75, -0.25], [1.0, -1.0], [-1.0, 0.0]]
    p.save(tmp_path / "lin.bin")
    assert Policy.load(tmp_path / "lin.bin").networks == p.networks
    assert json.loads((tmp_path / "lin.json").read_text())["trained_by"] == "test/x"


def test_rust_policy_runs_in_python_with_its_heldout_j(rust_run: Path) -> None:
    """A Rust-trained policy.bin run here over the gymnasium vector env on its run's held-out
    roads gives the J̄ the trainer stored, to the bit (the observation maps, the episode loop)."""
    from halfcar_gym import HalfCarVectorEnv
    from halfcar_gym.scoring import heldout_seed, mean_in_order, run_episode

    pol = Policy.load(rust_run)
    env = HalfCarVectorEnv(64, config=pol.config)
    try:
        pol.adapt_to(env.obs_scales)
        assert mean_in_order(run_episode(env, pol.act, heldout_seed(pol.seed))) == pol.heldout_j
    finally:
        env.close()


def killed_then_resumed(tmp_path: Path, args: list[str]) -> int:
    """``halfcar-train train ARGS`` uninterrupted, then ``train_ray ARGS`` SIGKILLed as soon as its
    first checkpoint is written and continued with ``--resume``: asserts the resumed run's log and
    champion are the uninterrupted run's; returns the generations the killed run's log held."""
    rust = tmp_path / "rust"
    subprocess.run([train_bin(), "train", *args, "--out", str(rust)], check=True, capture_output=True, timeout=600)
    out = tmp_path / "py"
    p = subprocess.Popen(
        [sys.executable, "-m", "halfcar_gym.train_ray", "--address", "local", *args, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 300
    while not (out / "checkpoint.bin").exists() and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    p.kill()
    p.wait(timeout=30)
    assert not (out / "policy.bin").exists(), "the run finished before the kill: lengthen it"
    done = len((out / "log.csv").read_text().splitlines()) - 1
    r = train_ray(["--resume", str(out)])
    assert r.returncode == 0, r.stderr
    assert log_without_wall(out / "log.csv") == log_without_wall(rust / "log.csv")
    same_policy(Policy.load(rust), Policy.load(out))
    return done


def test_a_killed_driver_resumes_to_the_same_run(tmp_path: Path) -> None:
    """SIGKILL the driver as soon as its first checkpoint is written, then `--resume`: the log
    and the champion of the uninterrupted Rust run (the checkpoint is the Rust trainer's)."""
    args = ["--generations", "12", "--population", "8", "--roads", "4", "--train-duration", "1.0", *SETS]
    done = killed_then_resumed(tmp_path, [*args, "--no-report", "-q"])
    assert 1 <= done < 12


def test_ctrl_c_stops_the_driver(tmp_path: Path) -> None:
    """SIGINT (Ctrl-C) while the Rust trainer runs: the callback sees it at the next generation
    and the driver exits with 130 and a hint to resume, within seconds."""
    args = ["--generations", "5000", "--population", "8", "--roads", "2", "--train-duration", "1.0", *SETS]
    out = tmp_path / "run"
    p = subprocess.Popen(
        [sys.executable, "-m", "halfcar_gym.train_ray", "--address", "local", *args, "--out", str(out), "-q"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 300
    while not (out / "checkpoint.bin").exists() and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    t0 = time.monotonic()
    p.send_signal(signal.SIGINT)
    _, err = p.communicate(timeout=60)
    assert p.returncode == 130 and "--resume" in err, (p.returncode, err)
    assert time.monotonic() - t0 < 30
    assert not (out / "policy.bin").exists()


def test_linear_arch_on_the_full_preview_observation_equals_halfcar_train(tmp_path: Path) -> None:
    """`--arch linear` on `full_preview` (the mechanical states and the road ahead, a delayed
    road 0.1 s ahead): the same log, gains and held-out scores (preview-LQR among them)."""
    args = ["--arch", "linear", "--generations", "3", "--population", "8", "--roads", "2", "--train-duration", "1.0"]
    args += [*SETS, "--no-report", "-q"]
    args += ["--set", "road.rear=delayed", "--set", "road.preview=0.1", "--set", "road.preview_samples=4"]
    args += ["--set", "observation=full_preview"]
    a, b = train_both(args, tmp_path)
    assert [n["layers"] for n in b.networks] == [[18, 2]] and b.observation == "full_preview"
    same_policy(a, b)
    assert "preview-LQR" in [s.name for s in b.scores]
    p = train_ray(["--arch", "joint:0"], timeout=60)
    assert p.returncode == 1 and '--arch "joint:0"' in p.stderr and "per_axle" in p.stderr, p.stderr


def test_driver_reports_config_errors_by_key(tmp_path: Path) -> None:
    p = train_ray(["--set", "road.speed=-3", "--out", str(tmp_path)], timeout=60)
    assert p.returncode == 1 and "road.speed" in p.stderr, p.stderr
    p = train_ray(["--bogus"], timeout=60)
    assert p.returncode == 2 and "--bogus" in p.stderr, p.stderr
    with pytest.raises(ConfigError, match="bogus"):
        effective_config(None, ["road.bogus=1"])


def _train_config(duration: float = 1.0) -> dict:
    """The training config of the small runs (the `sensors` observation, `duration` s)."""
    return effective_config(None, [f"sim.duration={duration}", "sim.warmup=0.5", 'observation="sensors"'])


def test_the_rust_worker_answers_chunks_and_episodes(tmp_path: Path) -> None:
    """`halfcar-train worker` (the Ray actors' evaluator): a chunk of a generation gives its
    individuals' J̄ of the whole generation (how the actors split it), `episodes` answers J̄ and
    the six mean squares per individual, and a malformed request is answered with an error
    naming the field."""
    from halfcar_gym._worker import NativeWorker, RustWorker, WorkerError

    train_bin()
    cfg = _train_config()
    genes = np.random.default_rng(1).normal(0, 0.3, (6, GENES))
    native = NativeWorker(threads=2)
    try:
        whole, _ = native.evaluate(cfg, ARCH, 4, genes, 77)
        part, _ = native.evaluate(cfg, ARCH, 4, genes[2:5], 77)
        assert part.tolist() == whole[2:5].tolist()
        eps, _ = native.evaluate(cfg, ARCH, 4, genes, 77, episodes=True)
        assert eps.shape == (6, 7) and eps[:, 0].tolist() == whole.tolist() and np.all(eps[:, 1:] > 0)
        assert len(native.heldout(cfg, ARCH, genes[0], 8, 5)) == 8
        assert native.spec(cfg)["obs_dim"] == 9
        w = native.worker
        assert isinstance(w, RustWorker)
        with pytest.raises(WorkerError, match="expected"):
            w.call({"op": "evaluate", "config": cfg, "arch": ARCH, "roads": 4, "seed": 1, "individuals": 2})
        assert w.call({"op": "ping"})[0]["threads"] == 2
    finally:
        native.close()


def test_genes_are_packed_for_ray_exactly() -> None:
    from halfcar_gym._worker import PACK_BYTES, pack_genes, unpack_genes

    for shape in [(1, 194), (256, 194), (3, 1)]:
        g = np.random.default_rng(0).normal(size=shape)
        cols, parts = pack_genes(g)
        assert all(len(p) <= PACK_BYTES for p in parts)
        back = unpack_genes(cols, parts)
        assert back.shape == g.shape and back.tobytes() == g.tobytes(), shape
    with pytest.raises(ValueError, match="genes of shape"):
        pack_genes(np.zeros(5))


# ------------------------------------------------------------------------------------------ Ray


@pytest.fixture(scope="module")
def ray_cluster() -> object:
    """A local Ray cluster of 2 CPUs (its workers inherit HALFCAR_ENV_BIN from this process).

    Its session files (logs, sockets) go to a directory of its own that is removed afterwards:
    Ray's default, /tmp/ray, keeps every session forever. The directory is made directly under the
    temp dir because Ray's socket paths must stay within the 107-byte limit of AF_UNIX.
    """
    ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install 'halfcar-gym[ray]')")
    temp = tempfile.mkdtemp(prefix="halfcar-ray-")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, _temp_dir=temp)
    try:
        yield ray
    finally:
        ray.shutdown()
        shutil.rmtree(temp, ignore_errors=True)


def _actor_servers_gone(pids: list[int]) -> bool:
    """No ``halfcar-env serve`` and no ``halfcar-train worker`` of these actors runs."""
    out = subprocess.run(
        ["pgrep", "-af", "halfcar-env serve|halfcar-train worker"], capture_output=True, text=True
    ).stdout
    return not any(f"pyenv-{p}-" in line for line in out.splitlines() for p in pids)


def test_two_ray_actors_equal_the_single_process_run(ray_cluster: object, rust_run: Path, tmp_path: Path) -> None:
    from halfcar_gym.distributed import RayBackend
    from halfcar_gym.train_ray import train

    backend = RayBackend(2, timeout=300)
    pids = backend.pids()
    try:
        assert len(set(pids)) == 2
        assert train([*RUN, *SETS, "--out", str(tmp_path), "-q", "--no-report"], backend) == 0
        # the generations (and the finalists' validation) really ran on both actors
        assert len(backend.timings) > 3 and all(n > 0 for _, _, n in backend.timings)
        # each actor's worker runs on the one CPU Ray gave it
        assert backend.worker_threads() == [1, 1]
    finally:
        backend.close()
    assert log_without_wall(tmp_path / "log.csv") == log_without_wall(rust_run / "log.csv")
    same_policy(Policy.load(rust_run), Policy.load(tmp_path))
    assert (tmp_path / "ray.csv").read_text().startswith("call,wall_s,slowest_actor_s,ray_overhead_s,car_steps_per_s")
    deadline = time.monotonic() + 10
    while not _actor_servers_gone(pids) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _actor_servers_gone(pids), "an actor's halfcar-train worker outlived the actor"


def _generation(backend: object, cfg: dict, genes: np.ndarray) -> list[float]:
    return backend.evaluate(cfg, ARCH, 4, genes, 1234).tolist()  # type: ignore[attr-defined]


@pytest.mark.parametrize("victim", ["actor", "server"])
def test_a_killed_actor_or_server_is_recovered_with_the_same_result(ray_cluster: object, victim: str) -> None:
    from halfcar_gym.distributed import RayBackend

    # 256 individuals × 4 roads × 60 s (30000 steps, 31 M car-steps). The kill lands a third of
    # the way into a timed warm generation, so the test does not depend on the machine's speed
    # (a fixed 0.5 s wait outlasted the whole 30 s generation on the Zen 5 VM).
    genes = np.random.default_rng(0).normal(0, 0.3, (256, GENES))
    backend = RayBackend(2, timeout=300)
    try:
        cfg = _train_config(duration=60.0)
        want = _generation(backend, cfg, genes)  # also starts both actors' servers
        t0 = time.monotonic()
        assert _generation(backend, cfg, genes) == want
        warm = time.monotonic() - t0
        before = backend.pids()
        servers = backend.server_pids()
        got: list[list[float]] = []
        t = threading.Thread(target=lambda: got.append(_generation(backend, cfg, genes)))
        t.start()
        time.sleep(warm / 3)
        assert t.is_alive(), f"the generation ended before the kill ({warm / 3:.2f} s in, of {warm:.2f} s)"
        os.kill(before[1] if victim == "actor" else servers[1][0], signal.SIGKILL)
        t.join(timeout=240)
        assert not t.is_alive(), "the generation did not complete after the kill"
        assert got == [want]
        after = backend.pids()
        if victim == "actor":
            assert after[1] != before[1] and after[0] == before[0], "Ray did not restart the killed actor"
        else:
            assert after == before and backend.server_pids()[1] != servers[1], "the actor did not start a new server"
    finally:
        backend.close()


def test_the_driver_gives_up_after_its_timeout(ray_cluster: object) -> None:
    from halfcar_gym.distributed import RayBackend

    # 256 individuals × 4 roads × 240 s (120000 steps, 123 M car-steps): 16× the 64 × 60 s
    # generation that once finished inside a 0.5 s timeout on the Zen 5 VM, against a 0.2 s timeout
    genes = np.zeros((256, GENES))
    cfg = _train_config(duration=240.0)
    backend = RayBackend(2, timeout=0.2)
    try:
        t0 = time.monotonic()
        with pytest.raises(HalfCarTimeoutError, match="within 0.2 s"):
            _generation(backend, cfg, genes)
        assert time.monotonic() - t0 < 30
    finally:
        backend.close()


GRID = ["--policies", "skyhook,lqr", "--roads", "B,C", "--speeds", "10,20", "--seeds", "8", "--seed", "3"]
GRID += ["--set", "sim.duration=1.5"]


def _rust_grid(tmp_path: Path) -> Path:
    out = tmp_path / "rust"
    subprocess.run([train_bin(), "benchmark", *GRID, "--out", str(out), "--quiet"], check=True, capture_output=True)
    return out


def test_the_distributed_grid_writes_the_in_process_results_csv(ray_cluster: object, tmp_path: Path) -> None:
    """benchmark_ray with its cells on 2 Ray actors (and on one local worker) writes the
    results.csv of `halfcar-train benchmark` with the same options, byte for byte."""
    from halfcar_gym import benchmark_ray
    from halfcar_gym.distributed import RayBackend

    want = (_rust_grid(tmp_path) / "results.csv").read_bytes()
    cfg = effective_config(None, ["sim.duration=1.5"])
    backend = RayBackend(2, timeout=300)
    try:
        s = benchmark_ray.run(
            lambda tasks: backend.bench_cells_with(cfg, 8, 3, tasks),
            cfg,
            ["skyhook", "lqr"],
            ["B", "C"],
            [10.0, 20.0],
            8,
            3,
            tmp_path / "ray",
            2,
        )
        assert s["cells"] == 12  # passive added first, as in-process
        assert len(set(backend.pids())) == 2
    finally:
        backend.close()
    assert (tmp_path / "ray" / "results.csv").read_bytes() == want
    p = subprocess.run(
        [sys.executable, "-m", "halfcar_gym.benchmark_ray", "--address", "local", *GRID, "--out", str(tmp_path / "l")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "l" / "results.csv").read_bytes() == want
    p = subprocess.run(
        [sys.executable, "-m", "halfcar_gym.benchmark_ray", "--address", "local", "--policies", "bogus"]
        + ["--out", str(tmp_path / "bad")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert p.returncode == 2 and "bogus" in p.stderr, p.stderr


def test_a_worker_runs_as_many_threads_as_ray_gives_its_actor_cpus(ray_cluster: object) -> None:
    from halfcar_gym.distributed import RayBackend

    backend = RayBackend(1, num_cpus=2, timeout=120)
    try:
        assert backend.worker_threads() == [2]
    finally:
        backend.close()


# ------------------------------------------------------------------------- the scenario suite on Ray

#: a short scenario grid: a random road (3 cars) and two events (one car each)
SCN_GRID = ["--scenarios", "bump,iso-c-20,kerb", "--policies", "skyhook,lqr", "--seeds", "3", "--seed", "2"]
#: files of a scenario grid that must be the CLI's byte for byte (results.md and report.html
#: also report the wall time, car-steps/s and thread count)
SCN_FILES = ["results.csv", "suite.csv", "suite.json", "improvement.svg", "improvement.png"]


def _rust_scenario_grid(tmp_path: Path) -> tuple[Path, str]:
    out = tmp_path / "rust"
    p = subprocess.run(
        [train_bin(), "benchmark", *SCN_GRID, "--out", str(out), "--quiet"],
        check=True,
        capture_output=True,
        text=True,
        timeout=600,
    )
    return out, p.stdout


def test_the_scenario_grid_on_two_ray_actors_writes_the_cli_files(ray_cluster: object, tmp_path: Path) -> None:
    """benchmark_ray --scenarios with its runs on 2 Ray actors (and on one local worker) writes
    the results.csv, suite.csv, suite.json and plots of `halfcar-train benchmark --scenarios`,
    byte for byte, and prints its suite score."""
    from halfcar_gym import benchmark_ray
    from halfcar_gym.distributed import RayBackend

    rust, suite = _rust_scenario_grid(tmp_path)
    assert suite.startswith("suite score v"), suite
    grid = benchmark_ray.scenario_grid(
        effective_config(None, []), ["skyhook", "lqr"], ["bump", "iso-c-20", "kerb"], None, 3, 2
    )
    backend = RayBackend(2, timeout=300)
    done: list[int] = []
    try:

        def runs_on(tasks: list[dict], on_done: object) -> list[dict]:
            return backend.scenario_runs(grid, tasks, lambda k: done.append(k))

        s = benchmark_ray.run_scenarios(runs_on, grid, tmp_path / "ray", 2)
        # passive added first, 3 × 3 runs, every one reported done; both actors ran some
        assert s["runs"] == 9 and len(done) == 9 and sum(done) == s["car_steps"]
        assert all(len(p) == 1 for p in backend.server_pids())
    finally:
        backend.close()
    assert s["suite"] == suite
    for f in SCN_FILES:
        assert (tmp_path / "ray" / f).read_bytes() == (rust / f).read_bytes(), f
    p = subprocess.run(
        [sys.executable, "-m", "halfcar_gym.benchmark_ray", "--address", "local", *SCN_GRID, "--quiet"]
        + ["--out", str(tmp_path / "l")],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert p.returncode == 0, p.stderr
    assert p.stdout == suite
    for f in SCN_FILES:
        assert (tmp_path / "l" / f).read_bytes() == (rust / f).read_bytes(), f


def test_the_long_scenario_runs_go_first_to_the_first_free_actor() -> None:
    """The scheduler of RayBackend.scenario_runs on stand-in actors (a fast and a slow one, each
    running its queue in order): longest first, each next task to the actor that frees a slot
    first, answers in task order."""
    pytest.importorskip("ray")
    import halfcar_gym.distributed as d

    steps = {"a": 100, "b": 400, "c": 200, "d": 300, "e": 50, "t1": 4, "t2": 3, "t3": 2, "t4": 1, "t5": 1}
    tasks = [{"policy": "p", "scenario": k, "car_steps": v} for k, v in steps.items()]
    clock = {"t": 0.0}

    class Ref:
        def __init__(self, finish: float, scenarios: list[str]) -> None:
            self.finish, self.scenarios = finish, scenarios

    class Actor:
        def __init__(self, speed: float) -> None:
            self.speed, self.busy, self.got = speed, 0.0, []
            self.scenario_run_many = self

        def remote(self, grid: object, pairs: list[tuple[str, str]]) -> Ref:
            self.got.append("+".join(s for _, s in pairs))
            self.busy = max(self.busy, clock["t"]) + sum(steps[s] for _, s in pairs) / self.speed
            return Ref(self.busy, [s for _, s in pairs])

    class FakeRay:
        exceptions = d.ray.exceptions

        @staticmethod
        def put(x: object) -> object:
            return x

        @staticmethod
        def wait(refs: list[Ref], num_returns: int, timeout: float) -> tuple[list[Ref], list[Ref]]:
            first = min(refs, key=lambda r: r.finish)
            clock["t"] = first.finish
            return [first], [r for r in refs if r is not first]

        @staticmethod
        def get(refs: list[Ref], timeout: float) -> list[list[dict]]:
            return [[{"scenario": x} for x in r.scenarios] for r in refs]

    def schedule(depth: int) -> tuple[list[str], list[str]]:
        fast, slow = Actor(10.0), Actor(1.0)
        b = object.__new__(d.RayBackend)
        b.actors, b.timeout = [fast, slow], 60.0
        clock["t"] = 0.0
        real = d.ray
        d.ray = FakeRay  # type: ignore[assignment]
        try:
            out = b.scenario_runs({}, tasks, depth=depth)
        finally:
            d.ray = real
        assert [o["scenario"] for o in out] == list(steps)
        return fast.got, slow.got

    # one at a time: b (400) to the fast actor, d (300) to the slow one; the fast one is free
    # first (t = 40) and gets c, then a, then e; the slow one, busy until t = 300, nothing else;
    # the runs below 5 % of the longest (t1..t5) go last in 2 bundles (actors × depth)
    assert schedule(1) == (["b", "c", "a", "e", "t1+t3+t5", "t2+t4"], ["d"])
    # two queued per actor: b, c to the fast one and d, a to the slow one at once; the fast one
    # frees a slot first (b done at t = 40) and gets e, then the 4 bundles of the short runs
    assert schedule(2) == (["b", "c", "e", "t1+t5", "t2", "t3", "t4"], ["d", "a"])


@pytest.mark.parametrize(
    "args, want",
    [
        (["--scenarios", "no-such-scenario"], "unknown scenario \"no-such-scenario\""),
        (["--scenarios", "bump", "--policies", "bogus"], "scenario \"bump\": policy \"bogus\""),
        (["--scenarios", "bump", "--roads", "C"], "--scenarios cannot be used with --roads"),
    ],
)
def test_bad_scenario_grids_are_clear_errors_and_write_nothing(args: list[str], want: str, tmp_path: Path) -> None:
    out = tmp_path / "bad"
    p = subprocess.run(
        [sys.executable, "-m", "halfcar_gym.benchmark_ray", "--address", "local", *args, "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert p.returncode == 2 and want in p.stderr, p.stderr
    assert not out.exists()


#: a short scenario training: 6 individuals on 2 roads of 0.6 s of iso-c-20 (weight 2) and the
#: bump, 3 generations
SCN_RUN = ["--scenarios", "iso-c-20:2,bump", "--generations", "3", "--population", "6", "--roads", "2"]
SCN_RUN += ["--train-duration", "0.6", *SETS, "--no-report", "-q"]


@pytest.mark.parametrize("algo", ["ga", None])
def test_scenario_training_on_two_ray_actors_equals_halfcar_train(
    ray_cluster: object, algo: str | None, tmp_path: Path
) -> None:
    """train_ray --scenarios with its generations on 2 Ray actors (each scoring its chunk
    against the passive car re-run on the same roads): halfcar-train train --scenarios's log,
    champion and held-out scenario results, to the bit; with the GA and the default search."""
    from halfcar_gym.distributed import RayBackend
    from halfcar_gym.train_ray import train

    args = [*SCN_RUN, *(["--algo", algo] if algo else [])]
    rust = tmp_path / "rust"
    subprocess.run([train_bin(), "train", *args, "--out", str(rust)], check=True, capture_output=True, timeout=600)
    backend = RayBackend(2, timeout=300)
    try:
        assert train([*args, "--out", str(tmp_path / "ray")], backend) == 0
        assert len(backend.timings) >= 3 and all(len(p) == 1 for p in backend.server_pids())
    finally:
        backend.close()
    ray_ = tmp_path / "ray"
    assert log_without_wall(ray_ / "log.csv") == log_without_wall(rust / "log.csv")
    same_policy(Policy.load(rust), Policy.load(ray_))
    # the held-out scenario table names the champion by its path (the run folders differ)
    held = [(d / "scenarios" / "results.csv").read_text().replace(str(d), "RUN") for d in (rust, ray_)]
    assert held[0] == held[1] and "RUN/policy.bin" in held[0]
    calls = (ray_ / "ray.csv").read_text().splitlines()
    assert len(calls) > 3 and all(float(c.split(",")[-1]) > 0 for c in calls[1:])


def test_a_killed_scenario_driver_resumes_to_the_same_run(tmp_path: Path) -> None:
    """train_ray --scenarios killed after its first checkpoint, then --resume: the uninterrupted
    Rust run's log and champion."""
    args = [("20" if a == "3" else a) for a in SCN_RUN]  # 20 generations
    assert args[args.index("--generations") + 1] == "20"
    killed_then_resumed(tmp_path, args)
