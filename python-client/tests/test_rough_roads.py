"""MODEL.md §10 through the Python client: every new road key through ``config=``, the transient
metrics in ``metrics()``, the same numbers as ``halfcar-env simulate``, and the same errors."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import halfcar_gym  # noqa: F401  (registers the env ids)
from halfcar_gym import ConfigError, HalfCarVectorEnv

ROADS = Path(__file__).resolve().parents[2] / "testdata" / "roads"
TRANSIENT = (
    "body_acc_peak",
    "pitch_acc_peak",
    "passenger_acc_peak",
    "front_travel_max",
    "rear_travel_max",
    "front_tyre_load_min_ratio",
    "rear_tyre_load_min_ratio",
    "passenger_vdv",
    "passenger_mtvv",
    "bump_stop_fraction",
)

BUMP = {
    "control": {"mode": "passive"},
    "sim": {"duration": 2.0, "warmup": 0.0},
    "road": {
        "source": "flat",
        "speed": 10.0,
        "events": [{"kind": "pothole", "at": 5.0, "depth": 0.06, "length": 0.6}],
    },
}


def toml_of(cfg: dict) -> str:
    lines = []
    for section, body in cfg.items():
        events = body.pop("events", []) if isinstance(body, dict) else []
        lines.append(f"[{section}]")
        for k, v in body.items():
            lines.append(f"{k} = {json.dumps(v)}")
        for e in events:
            lines.append(f"[[{section}.events]]")
            lines.extend(f"{k} = {json.dumps(v)}" for k, v in e.items())
    return "\n".join(lines) + "\n"


def test_crg_road_through_gym_make() -> None:
    cfg = {
        "road": {"source": "crg", "file": str(ROADS / "belgian_block.crg"), "speed": 10.0, "crg_v": 0.5},
        "sim": {"duration": 1.5, "warmup": 0.0},
    }
    env = gym.make("halfcar/HalfCar-v0", config=cfg)
    try:
        obs, _ = env.reset(seed=1)
        first = obs.copy()
        for _ in range(500):
            obs, r, term, trunc, _ = env.step(np.zeros(2, np.float32))
            assert np.isfinite(obs).all() and not term
        m = env.unwrapped.metrics()
        for k in TRANSIENT:
            assert k in m, k
        assert m["body_acc_peak"] > 0.5, "a Belgian block shakes the body"
        # a deterministic road: another seed, the same road
        obs2, _ = env.reset(seed=2)
        assert np.array_equal(first, obs2)
    finally:
        env.close()


def test_python_metrics_equal_halfcar_env_simulate(binary: str, tmp_path: Path) -> None:
    f = tmp_path / "bump.toml"
    f.write_text(toml_of(json.loads(json.dumps(BUMP))))
    out = subprocess.run(
        [binary, "simulate", "--cars", "1", "--json", "--config", str(f)], capture_output=True, text=True, check=True
    )
    rust = json.loads(out.stdout)
    env = HalfCarVectorEnv(num_envs=1, config=BUMP)
    try:
        env.reset(seed=0)
        for _ in range(env.max_episode_steps):
            env.step(np.zeros((1, 2), np.float32))
        m = env.metrics()
    finally:
        env.close()
    for k in TRANSIENT + ("J", "tyre_liftoff_fraction"):
        assert float(m[k][0]) == rust[k], f"{k}: Python {m[k][0]!r} vs halfcar-env simulate {rust[k]!r}"
    assert rust["front_tyre_load_min_ratio"] == 0.0, "the 6 cm pothole at 10 m/s lifts the front wheel"


@pytest.mark.parametrize(
    ("road", "needle"),
    [
        ({"source": "crg", "file": "/nonexistent/road.crg"}, "/nonexistent/road.crg"),
        ({"source": "profile"}, "road.file"),
        ({"speed_profile": [[0.0, 10.0], [1.0, -2.0]]}, "road.speed_profile[1][1]"),
        ({"speed_profile": [[1.0, 10.0], [0.5, 5.0]]}, "road.speed_profile[1][0]"),
        ({"events": [{"kind": "bump", "at": 3.0, "height": 0.05, "length": 0.0}]}, "road.events[0].length"),
        ({"events": [{"kind": "bump", "at": 3.0, "height": 0.05, "length": 1.0}], "rear": "independent"}, "road.rear"),
        ({"source": "sideways"}, "iso8608"),
    ],
)
def test_bad_roads_are_config_errors(road: dict, needle: str) -> None:
    with pytest.raises(ConfigError, match=None) as e:
        HalfCarVectorEnv(num_envs=1, config={"road": road})
    assert needle in str(e.value), str(e.value)
