"""stable-baselines3: the VecEnv adapter's semantics, and PPO learning on it."""

from __future__ import annotations

import numpy as np
import pytest

sb3 = pytest.importorskip("stable_baselines3")

from stable_baselines3 import PPO
from stable_baselines3.common.env_checker import check_env as _unused  # noqa: F401
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.vec_env import VecMonitor

from halfcar_gym import HalfCarVectorEnv
from halfcar_gym.sb3 import HalfCarVecEnv

# 10 ms control period, 1 s episodes: 100 steps per episode
CONFIG = {"sim": {"duration": 1.0, "warmup": 0.0, "substeps": 10}}


def test_vecenv_same_step_autoreset_and_infos() -> None:
    n = 4
    venv = HalfCarVecEnv(num_envs=n, config={"sim": {"duration": 0.01, "warmup": 0.0}})
    ref = HalfCarVectorEnv(n, config={"sim": {"duration": 0.01, "warmup": 0.0}})
    try:
        venv.seed(5)
        obs = venv.reset()
        robs, _ = ref.reset(seed=5)
        np.testing.assert_array_equal(obs, robs)
        a = np.zeros((n, 2), np.float32)
        for k in range(10):
            obs, rew, done, infos = venv.step(a)
            robs, rrew, rterm, rtrunc, _ = ref.step(a)
            np.testing.assert_array_equal(rew, rrew)
            if k < 9:
                assert not done.any()
                np.testing.assert_array_equal(obs, robs)
        assert done.all()
        for i in range(n):
            np.testing.assert_array_equal(infos[i]["terminal_observation"], robs[i])
            assert infos[i]["TimeLimit.truncated"] is True
        # the returned obs is the first of the new episode: what the server's next step gives
        robs2, rrew2, *_ = ref.step(a)
        np.testing.assert_array_equal(obs, robs2)
        np.testing.assert_array_equal(rrew2, 0.0)
        assert venv.get_attr("max_episode_steps") == [10] * n
    finally:
        venv.close()
        ref.close()


def mean_reward(venv: HalfCarVecEnv, policy, steps: int = 100) -> float:
    venv.seed(1000)
    obs = venv.reset()
    total = 0.0
    for _ in range(steps):
        obs, rew, _, _ = venv.step(policy(obs))
        total += float(rew.mean())
    return total / steps


def test_ppo_learns_on_the_vecenv() -> None:
    n = 16
    venv = VecMonitor(HalfCarVecEnv(num_envs=n, config=CONFIG))
    eval_env = HalfCarVecEnv(num_envs=n, config=CONFIG)
    try:
        rng = np.random.default_rng(0)
        random_score = mean_reward(eval_env, lambda o: rng.uniform(-1, 1, (n, 2)).astype(np.float32))
        model = PPO(
            "MlpPolicy",
            venv,
            n_steps=64,
            batch_size=256,
            n_epochs=5,
            learning_rate=1e-3,
            seed=0,
            device="cpu",
            verbose=0,
        )
        # no output formats: SB3's default logger would leave an empty /tmp/SB3-<time> per run
        model.set_logger(Logger(folder=None, output_formats=[]))
        before = mean_reward(eval_env, lambda o: model.predict(o, deterministic=False)[0])
        model.learn(total_timesteps=6144)
        stochastic = mean_reward(eval_env, lambda o: model.predict(o, deterministic=False)[0])
        deterministic = mean_reward(eval_env, lambda o: model.predict(o, deterministic=True)[0])
        print(
            f"mean step reward: uniform random {random_score:.3f}, PPO before {before:.3f}, "
            f"after: stochastic {stochastic:.3f}, deterministic {deterministic:.3f}"
        )
        assert deterministic > random_score  # the trained policy beats a random policy
        assert stochastic > before  # and training improved the policy it explores with
    finally:
        venv.close()
        eval_env.close()


def test_vecenv_one_car_diverges() -> None:
    """Only car 0 ends (divergence under a huge force): it restarts in the same step, the others
    advance one extra control period with the same action (documented approximation)."""
    cfg = {"control": {"max_force": 50000.0}, "sim": {"duration": 1.0, "warmup": 0.0, "substeps": 10}}
    venv = HalfCarVecEnv(num_envs=4, config=cfg)
    try:
        venv.seed(0)
        venv.reset()
        a = np.zeros((4, 2), np.float32)
        a[0] = [1.0, 1.0]
        returns = np.zeros(4)
        for k in range(50):
            obs, rew, done, infos = venv.step(a)
            returns += rew
            if done.any():
                break
        assert done.tolist() == [True, False, False, False]
        # the episode contract: the terminating step pays DIVERGED_COST (100) for itself and every
        # control period left (100 per 1 s episode, k done before), as the Rust env does
        assert rew[0] == np.float32(-100.0 * (100 - k)), (k, rew[0])
        assert returns[0] < -100.0 * (100 - k) and returns[0] < 10 * returns[1:].min()
        assert "terminal_observation" in infos[0] and infos[0]["TimeLimit.truncated"] is False
        assert all("terminal_observation" not in i for i in infos[1:])
        assert np.all(np.isfinite(obs)) and np.abs(obs[0]).max() < np.abs(infos[0]["terminal_observation"]).max()
        obs, rew, done, infos = venv.step(np.zeros((4, 2), np.float32))
        assert not done.any()
    finally:
        venv.close()
