"""gymnasium conformance, seeding, spaces, copy semantics, vector == single."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import halfcar_gym
from halfcar_gym import HalfCarEnv, HalfCarVectorEnv

SHORT = {"sim": {"duration": 0.2, "warmup": 0.0}}


def test_check_env_with_warnings_as_errors() -> None:
    env = HalfCarEnv(config=SHORT)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env, skip_render_check=True)
    finally:
        env.close()


# road preview (delayed road, 0.1 s ahead, 2 x 4 road samples); preview_state holds the 10
# mechanical states and every road sample from 100 steps ahead to 141 behind the front wheel
PREVIEW = {"road": {"rear": "delayed", "preview": 0.1, "preview_samples": 4}}


@pytest.mark.parametrize(
    "observation,dim",
    [
        ("paper", 1),
        ("sensors", 9),
        ("full", 12),
        ("preview", 9 + 8),
        ("preview_state", 10 + 100 + 142),
        ("full_preview", 10 + 8),
    ],
)
def test_make_spaces_and_presets(observation: str, dim: int) -> None:
    config = {**SHORT, **PREVIEW} if "preview" in observation else SHORT
    env = gym.make(halfcar_gym.ENV_ID, observation=observation, control_mode="semi_active", config=config)
    try:
        u = env.unwrapped
        assert isinstance(u, HalfCarEnv)
        assert env.observation_space == gym.spaces.Box(
            -np.finfo(np.float32).max, np.finfo(np.float32).max, (dim,), np.float32
        )
        assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        assert len(u.obs_names) == dim and u.obs_scales.shape == (dim,) and np.all(u.obs_scales > 0)
        assert u.max_episode_steps == 200
        obs, info = env.reset(seed=3)
        assert obs.dtype == np.float32 and obs.shape == (dim,) and info == {}
        obs, r, term, trunc, info = env.step(env.action_space.sample())
        assert isinstance(r, float) and isinstance(term, bool) and isinstance(trunc, bool)
    finally:
        env.close()


def test_make_vec_vector_entry_point() -> None:
    envs = gym.make_vec(halfcar_gym.ENV_ID, num_envs=4096, vectorization_mode="vector_entry_point")
    try:
        u = envs.unwrapped
        assert isinstance(u, HalfCarVectorEnv)
        assert envs.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP
        assert envs.num_envs == 4096
        assert envs.single_action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        assert envs.observation_space.shape == (4096, 9)
        obs, _ = envs.reset(seed=0)
        assert obs.shape == (4096, 9) and obs.dtype == np.float32
        obs, rew, term, trunc, _ = envs.step(envs.action_space.sample())
        assert rew.shape == (4096,) and term.dtype == np.bool_ and trunc.dtype == np.bool_
    finally:
        envs.close()


def run(env: gym.Env, seed: int, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    obs0, _ = env.reset(seed=seed)
    obs, rew = [obs0], []
    for a in actions:
        o, r, _, _, _ = env.step(a)
        obs.append(o)
        rew.append(r)
    return np.array(obs), np.array(rew)


def test_reset_seed_determinism() -> None:
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (100, 2)).astype(np.float32)
    env = HalfCarEnv(config=SHORT)
    try:
        a = run(env, 7, actions)
        b = run(env, 7, actions)
        c = run(env, 8, actions)
    finally:
        env.close()
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert not np.array_equal(a[0], c[0])
    # an unseeded reset after a seeded one is reproducible too (seeds drawn from np_random)
    e1, e2 = HalfCarEnv(config=SHORT), HalfCarEnv(config=SHORT)
    try:
        e1.reset(seed=5)
        e2.reset(seed=5)
        np.testing.assert_array_equal(run(e1, None, actions)[0], run(e2, None, actions)[0])  # type: ignore[arg-type]
    finally:
        e1.close()
        e2.close()


def test_vector_and_single_env_agree() -> None:
    n, seed, steps = 4, 11, 120
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1.2, 1.2, (steps, n, 2)).astype(np.float32)
    venv = HalfCarVectorEnv(n, config=SHORT, observation="full")
    try:
        vo, vr = run(venv, seed, actions)  # type: ignore[arg-type]
    finally:
        venv.close()
    for i in range(n):
        env = HalfCarEnv(config=SHORT, observation="full")
        try:
            so, sr = run(env, seed + i, actions[:, i])
        finally:
            env.close()
        np.testing.assert_array_equal(vo[:, i], so)
        np.testing.assert_array_equal(vr[:, i], sr)


def test_next_step_autoreset() -> None:
    venv = HalfCarVectorEnv(3, config={"sim": {"duration": 0.01, "warmup": 0.0}})
    try:
        assert venv.max_episode_steps == 10
        first, _ = venv.reset(seed=2)
        a = np.zeros((3, 2), np.float32)
        for k in range(10):
            obs, rew, term, trunc, _ = venv.step(a)
            assert not term.any()
            assert trunc.all() == (k == 9)
        obs, rew, term, trunc, _ = venv.step(a)
        assert not (term.any() or trunc.any())
        np.testing.assert_array_equal(rew, 0.0)
        assert obs.shape == first.shape
    finally:
        venv.close()


def test_copy_semantics() -> None:
    a = np.zeros((2, 2), np.float32)
    owned = HalfCarVectorEnv(2, config=SHORT)
    views = HalfCarVectorEnv(2, config=SHORT, copy=False)
    try:
        o1, _ = owned.reset(seed=1)
        v1, _ = views.reset(seed=1)
        np.testing.assert_array_equal(o1, v1)
        s1 = owned.step(a)[0]
        w1 = views.step(a)[0]
        np.testing.assert_array_equal(s1, w1)
        assert s1.flags.writeable  # a fresh array the caller owns
        keep = s1.copy()
        s2 = owned.step(a)[0]
        w2 = views.step(a)[0]
        np.testing.assert_array_equal(s1, keep)  # untouched by the next step
        np.testing.assert_array_equal(s2, w2)
        assert not np.shares_memory(s1, s2)
        assert w2.base is not None and not w2.flags.owndata  # a view into shared memory
    finally:
        owned.close()
        views.close()
