"""`wdrq.Env` and `wdrq.VectorEnv`: Gymnasium's checker, reproducibility, `wdrq eval`'s episodes."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import wdrq
from conftest import FIXTURES

MODEL = FIXTURES / "dqn-f32.wdrq"


def run_episodes(env, model, episodes, seed):
    """Greedy episodes through the Gymnasium interface; the final region of each."""
    regions, rewards = [], []
    state, _ = env.reset(seed=seed)
    for k in range(episodes):
        if k:
            state, _ = env.reset()
        total = 0.0
        while True:
            state, reward, terminated, truncated, info = env.step(model.act(state))
            total += reward
            if terminated or truncated:
                break
        regions.append(info["region"])
        rewards.append(total)
    return regions, rewards


def test_gymnasium_check_env():
    with warnings.catch_warnings():
        # The robot coordinates are unbounded on purpose (see the docstring).
        warnings.filterwarnings("ignore", message=".*infinity.*")
        warnings.filterwarnings("ignore", message=".*spec.*")
        check_env(wdrq.Env(), skip_render_check=True)
        check_env(wdrq.Env(noise="laplace:0.1", scenes="uniform"), skip_render_check=True)


def test_help_explains_the_spaces():
    doc = wdrq.Env.__doc__
    assert "Discrete(9)" in doc and "null action" in doc and "metres" in doc


@pytest.mark.parametrize("noise", [{}, {"noise": "laplace:0.15"}, {"noise_cov": 0.0}])
def test_episodes_match_wdrq_evaluate(noise):
    model = wdrq.Model.load(MODEL)
    regions, rewards = run_episodes(wdrq.Env(model=model, **noise), model, 150, seed=11)
    report = wdrq.evaluate(model, 150, seed=11, **noise)["report"]
    assert regions.count("goal") == report["reached_count"]
    assert regions.count("collision") == report["collided_count"]
    assert np.mean(rewards) == pytest.approx(report["reward_mean"], rel=1e-9, abs=1e-12)


def test_reset_is_reproducible_and_advances():
    env = wdrq.Env()
    a, _ = env.reset(seed=3)
    b, _ = env.reset()
    c, info = env.reset(seed=3)
    np.testing.assert_array_equal(a, c)
    assert not np.array_equal(a, b) and info["episode_index"] == 0
    assert env.observation_space.contains(a)


def test_vector_env_matches_single_envs():
    n, steps = 8, 120
    vec = wdrq.VectorEnv(n)
    states, info = vec.reset(seed=4)
    assert states.shape == (n, 8) and list(info["episode_index"]) == list(range(n))
    rng = np.random.default_rng(0)
    # Replay the same episode indices one by one in a single Env.
    trace = {j: [] for j in range(4 * n)}
    for _ in range(steps):
        actions = rng.integers(0, 9, n)
        indices = info["episode_index"].copy()
        states, rewards, term, trunc, info = vec.step(actions)
        for j in range(n):
            if indices[j] in trace:
                trace[indices[j]].append((int(actions[j]), float(rewards[j]), bool(term[j]), bool(trunc[j])))
        if (term | trunc).any():
            assert info["_final_obs"].tolist() == (term | trunc).tolist()
    single = wdrq.Env()
    single.reset(seed=4)
    for k in range(4 * n):
        if k:
            single.reset()
        for action, reward, term, trunc in trace[k]:
            _, r, te, tr, _ = single.step(action)
            assert (r, te, tr) == (pytest.approx(reward, abs=0, rel=1e-7), term, trunc)


def test_bad_env_input_raises():
    with pytest.raises(TypeError, match="unexpected keyword"):
        wdrq.Env(noize="gaussian:0.1")
    with pytest.raises(wdrq.WdrqError, match="at most one"):
        wdrq.Env(noise="zero", noise_cov=0.1)
    with pytest.raises(wdrq.WdrqError, match="nonsense"):
        wdrq.Env(noise="nonsense:1")
    with pytest.raises(wdrq.WdrqError, match="no-such-scenes"):
        wdrq.Env(scenes="no-such-scenes")
    with pytest.raises(wdrq.WdrqError, match=r"shape \(N, 2\)"):
        wdrq.Env(noise_samples=np.zeros((4, 3)))
    with pytest.raises(wdrq.WdrqError):
        wdrq.Env(noise_samples=np.array([[0.0, np.inf]]))
    env = wdrq.Env()
    with pytest.raises(wdrq.WdrqError, match="before reset"):
        env.step(0)
    env.reset(seed=0)
    with pytest.raises(wdrq.WdrqError, match="0..9"):
        env.step(9)
    with pytest.raises(wdrq.WdrqError, match="num_envs"):
        wdrq.VectorEnv(0)


def test_noise_samples_are_resampled():
    # A single sample: every step adds exactly it.
    env = wdrq.Env(noise_samples=np.array([[0.25, -0.5]]))
    s0, _ = env.reset(seed=1)
    s1, *_ = env.step(wdrq.NULL_ACTION)
    np.testing.assert_allclose(s1[:2] - s0[:2], [0.25, -0.5], atol=1e-6)
