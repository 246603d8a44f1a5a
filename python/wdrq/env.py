"""Gymnasium environments over wdrq's simulator (``wdrq eval``'s episodes, stepped from Python)."""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _wdrq

_SIMULATION_DOC = """
    Simulation keywords (all optional, ``wdrq eval``'s defaults):

    - ``scenes``: ``"authors"`` (default), ``"uniform"``, ``"uniform:MIN_SEP"`` or a TOML/JSON
      scene file (which also brings its dynamics).
    - at most one of ``noise`` (``"gaussian:0.15"``, ``"laplace:S"``, ``"uniform:S"``,
      ``"mixture:S"``, ``"drift:S:BX,BY"``, ``"zero"``), ``noise_cov`` (Gaussian N(0, S I)),
      ``noise_samples`` (an ``(N, 2)`` array, resampled with replacement) or ``noise_file``
      (CSV or JSON); default N(0, 0.15 I).
    - ``lambda_``: the authors' generator's bound on the start-goal distance (default 20).
    - ``max_steps``: the step limit (default 50).
    - ``model``: a :class:`wdrq.Model` whose reward and dynamics the episodes use, as
      ``wdrq eval`` uses the evaluated model's (default: the paper's).
"""

_SPACES_DOC = """
    Observation: the paper's MDP state, 8 float32 values in metres: robot x, y; goal centre
    x, y; obstacle 1 centre x, y; obstacle 2 centre x, y. The goal and obstacle centres lie in
    the map box; the robot's coordinates are unbounded, because the step that leaves the map
    (a collision, which ends the episode) may go past it.

    Action: ``Discrete(9)``. Action ``k < 8`` moves one unit at ``k * 45`` degrees
    counter-clockwise from +x; action 8 is the null action (stay). The noise ``w`` is added
    to every step: ``x' = A x + B u + w``.

    Reward: policy-core's smoothed reward of the next position (the paper's, with the
    model's constants when a model is given).

    Termination: the robot reaches the goal, enters an obstacle or leaves the map
    (``terminated``), or the step limit passes (``truncated``). ``info`` holds ``region``
    (``"free"``, ``"goal"`` or ``"collision"``), ``position``, ``steps`` and ``episode_index`` (not ``episode``, which
    Stable-Baselines3's Monitor fills with episode statistics).

    Seeding: ``reset(seed=s)`` starts episode 0 of seed ``s`` and each later ``reset()`` the
    next episode; episode ``k`` of seed ``s`` draws its scene, start and noise exactly as
    ``wdrq eval --seed s`` draws its episode ``k``.
"""


def _observation_space(core: Any) -> spaces.Box:
    (x_lo, y_lo), (x_hi, y_hi) = core.map_bounds()
    low = np.array([-np.inf, -np.inf] + [x_lo, y_lo] * 3, dtype=np.float32)
    high = np.array([np.inf, np.inf] + [x_hi, y_hi] * 3, dtype=np.float32)
    return spaces.Box(low=low, high=high, dtype=np.float32)


class Env(gymnasium.Env):
    __doc__ = (
        "One robot in a two-obstacle scene, as ``wdrq eval`` simulates it.\n" + _SPACES_DOC + _SIMULATION_DOC
    )

    metadata = {"render_modes": []}

    def __init__(self, **simulation: Any) -> None:
        self._core = _wdrq.EnvCore(**simulation)
        self.observation_space = _observation_space(self._core)
        self.action_space = spaces.Discrete(_wdrq.ACTION_COUNT)
        self._seeded = False

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts episode 0 of ``seed``, or the next episode; returns ``(state, info)``."""
        super().reset(seed=seed)
        if seed is None and not self._seeded:
            seed = int(self.np_random.integers(0, 2**63))
        self._seeded = True
        return self._core.reset(seed)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Applies ``action`` and the next noise draw."""
        return self._core.step(int(action))

    def scene(self) -> dict[str, Any]:
        """The current episode's scene: map bounds, goal disk and obstacles."""
        return self._core.scene()

    @property
    def max_steps(self) -> int:
        """The step limit of an episode."""
        return self._core.max_steps


class VectorEnv(gymnasium.vector.VectorEnv):
    __doc__ = (
        "``num_envs`` copies of :class:`Env` stepped in one call in Rust.\n\n"
        "    Environments reset in the step their episode ends (Gymnasium's SAME_STEP\n"
        "    autoreset): that step returns the next episode's first state, and\n"
        "    ``infos['final_obs']`` (with the mask ``infos['_final_obs']``) holds the last\n"
        "    state of the episode that ended. ``reset(seed=s)`` gives environment ``j``\n"
        "    episode ``j`` of seed ``s``; each episode that ends is replaced by the next\n"
        "    unused episode index, in environment order. ``infos['episode_index']`` holds\n"
        "    each environment's current episode.\n" + _SPACES_DOC + _SIMULATION_DOC
    )

    metadata = {"autoreset_mode": gymnasium.vector.AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int, **simulation: Any) -> None:
        self._core = _wdrq.VectorEnvCore(num_envs, **simulation)
        self.num_envs = num_envs
        self.single_observation_space = _observation_space(self._core)
        self.single_action_space = spaces.Discrete(_wdrq.ACTION_COUNT)
        self.observation_space = gymnasium.vector.utils.batch_space(
            self.single_observation_space, num_envs
        )
        self.action_space = gymnasium.vector.utils.batch_space(self.single_action_space, num_envs)
        self._seeded = False
        self._np_random = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Starts episodes ``0..num_envs`` of ``seed`` (or the next ``num_envs`` episodes)."""
        if seed is not None:
            self._np_random, _ = gymnasium.utils.seeding.np_random(seed)
        elif not self._seeded:
            self._np_random, _ = gymnasium.utils.seeding.np_random(None)
            seed = int(self._np_random.integers(0, 2**63))
        self._seeded = True
        states, indices = self._core.reset(seed)
        return states, {"episode_index": indices}

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Steps every environment; see the class docstring for the autoreset."""
        actions = np.ascontiguousarray(actions, dtype=np.int64).reshape(self.num_envs)
        states, rewards, terminated, truncated, finals, indices = self._core.step(actions)
        infos: dict[str, Any] = {"episode_index": indices}
        ended = terminated | truncated
        if ended.any():
            final_obs = np.empty(self.num_envs, dtype=object)
            for j in np.flatnonzero(ended):
                final_obs[j] = finals[j]
            infos["final_obs"] = final_obs
            infos["_final_obs"] = ended
        return states, rewards.astype(np.float64), terminated, truncated, infos
