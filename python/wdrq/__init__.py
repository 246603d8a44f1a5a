"""wdrq: risk-averse robot path planning with Wasserstein distributionally robust DQN.

The package is a thin layer over the Rust crates of the wdrq workspace: the Q-networks are
run by policy-core (bit for bit what the firmware and the iceoryx2 server compute), and the
simulator, evaluator, quantizer, importer and trainer are the ``wdrq`` CLI's own code.

- :class:`Model` loads, runs, quantizes and exports ``.wdrq`` model files.
- :class:`Env` and :class:`VectorEnv` are Gymnasium environments with ``wdrq eval``'s scenes,
  noise, reward, termination and 50-step limit.
- :func:`evaluate` returns ``wdrq eval --json``'s report for a model or any callable.
- :func:`train` runs ``wdrq train`` with the CLI's options and returns the model.
"""

from ._wdrq import (
    ACTION_COUNT,
    EPISODE_STEPS,
    FORMATS,
    NULL_ACTION,
    STATE_LEN,
    Model,
    WdrqError,
    __version__,
    evaluate,
    train,
)
from .env import Env, VectorEnv

__all__ = [
    "ACTION_COUNT",
    "EPISODE_STEPS",
    "FORMATS",
    "NULL_ACTION",
    "STATE_LEN",
    "Env",
    "Model",
    "VectorEnv",
    "WdrqError",
    "__version__",
    "evaluate",
    "train",
]
