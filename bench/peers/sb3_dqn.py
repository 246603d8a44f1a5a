"""Stable-Baselines3 peer of `wdrq bench`'s DQN figure: env steps/s of DQN with the paper's
network (8-150-150-9, ReLU), batch 32, one gradient step per env step, on one thread.

The environment is a minimal Gymnasium one of the same shape (8 floats in, 9 moves, a
linear robot and a goal) so that SB3's own per-step cost, not a slow simulator, is what is
measured. Prints one JSON object.
"""

import json
import time

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import DQN


class PointRobot(gym.Env):
    """x' = x + u + w in [-10, 10]^2 with a goal and two obstacles as the state's last six."""

    observation_space = gym.spaces.Box(-20.0, 20.0, shape=(8,), dtype=np.float32)
    action_space = gym.spaces.Discrete(9)

    def __init__(self):
        self.rng = np.random.default_rng(0)
        self.state = np.zeros(8, dtype=np.float32)
        self.t = 0
        angles = np.arange(8) * np.pi / 4
        self.moves = np.vstack([np.c_[np.cos(angles), np.sin(angles)], [0.0, 0.0]]).astype(np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = self.rng.uniform(-10, 10, 8).astype(np.float32)
        self.t = 0
        return self.state.copy(), {}

    def step(self, action):
        w = self.rng.normal(0.0, 0.15 ** 0.5, 2).astype(np.float32)
        self.state[:2] = np.clip(self.state[:2] + self.moves[action] + w, -10, 10)
        self.t += 1
        d = float(np.linalg.norm(self.state[:2] - self.state[2:4]))
        done = d < 1.0
        return self.state.copy(), (1.0 if done else -0.01), done, self.t >= 50, {}


def main(steps=5_000, warmup=1_000):
    torch.set_num_threads(1)
    model = DQN(
        "MlpPolicy", PointRobot(), learning_starts=warmup, batch_size=32, train_freq=1,
        gradient_steps=1, buffer_size=5_000, target_update_interval=1_000,
        policy_kwargs={"net_arch": [150, 150]}, device="cpu", verbose=0, seed=0,
    )
    model.learn(total_timesteps=warmup)
    t0 = time.perf_counter()
    model.learn(total_timesteps=steps, reset_num_timesteps=False)
    dt = time.perf_counter() - t0
    print(json.dumps({"sb3_dqn_env_steps_per_second": steps / dt}))


if __name__ == "__main__":
    main()
