"""Stable-Baselines3 trains on `wdrq.Env`: the interface is what SB3 expects (a smoke test)."""

from __future__ import annotations

import pytest

import wdrq

sb3 = pytest.importorskip("stable_baselines3", reason="stable-baselines3 is not installed")


def test_sb3_dqn_runs_2000_steps():
    env = wdrq.Env(noise_cov=0.15)
    agent = sb3.DQN("MlpPolicy", env, learning_starts=200, buffer_size=5000, seed=0, verbose=0,
                    policy_kwargs={"net_arch": [150, 150]})
    agent.learn(total_timesteps=2000)
    assert agent.num_timesteps == 2000
    state, _ = env.reset(seed=0)
    action, _ = agent.predict(state, deterministic=True)
    assert 0 <= int(action) < wdrq.ACTION_COUNT
