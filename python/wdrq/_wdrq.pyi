"""Type stubs of the native module `wdrq._wdrq` (the Rust half of the package)."""

from os import PathLike
from typing import Any, Callable, Mapping, Sequence, Union

import numpy as np
import numpy.typing as npt

__version__: str
STATE_LEN: int
"""Values in a state: robot x, y; goal x, y; obstacle 1 x, y; obstacle 2 x, y (metres)."""
ACTION_COUNT: int
"""Actions: 0..7 move at k x 45 degrees from +x, 8 is the null action."""
NULL_ACTION: int
EPISODE_STEPS: int
"""The evaluator's step limit (50)."""
FORMATS: list[str]
"""Weight formats: f32, i16, i8, i8a16, i8o16, i8a16o16."""

_Path = Union[str, PathLike[str]]
_States = npt.ArrayLike

class WdrqError(ValueError):
    """A wdrq operation refused its input; the message names the file, line or field."""

class Model:
    """A Q-network in a `.wdrq` file (f32, i16 or the int8 family), run by policy-core."""

    @staticmethod
    def load(path: _Path) -> Model:
        """Loads and validates a `.wdrq` file."""
    @staticmethod
    def from_bytes(data: bytes) -> Model:
        """Validates the bytes of a `.wdrq` file."""
    @staticmethod
    def import_safetensors(path: _Path, **options: Any) -> Model:
        """Imports a safetensors file with `wdrq import`'s options as keywords."""
    @staticmethod
    def from_arrays(tensors: Mapping[str, npt.ArrayLike], **options: Any) -> Model:
        """A model from numpy weights (PyTorch `[out, in]` layout) under `wdrq import`'s options."""
    def to_bytes(self) -> bytes:
        """The file's bytes."""
    def save(self, path: _Path) -> None:
        """Writes the `.wdrq` file as it is."""
    @property
    def format(self) -> str:
        """Weight format, one of `FORMATS`."""
    @property
    def header_dict(self) -> dict[str, Any]:
        """The header as `wdrq inspect --json` prints it."""
    @property
    def scene(self) -> dict[str, Any]:
        """The scene the model was trained for."""
    @property
    def model_id(self) -> int:
        """The file's model id (its CRC)."""
    @property
    def path(self) -> str | None:
        """Where the model was loaded from, if from a file."""
    @property
    def quantization(self) -> dict[str, Any] | None:
        """The quantizer's report of a model made by `quantize`."""
    @property
    def shape(self) -> tuple[int, int]:
        """Inputs and outputs: (8, 9)."""
    def q_values(self, states: _States) -> npt.NDArray[np.float32]:
        """Q-values, (N, 9) float32, of (N, 8) raw states; (9,) for one (8,) state."""
    def q_integers(self, states: _States) -> npt.NDArray[np.int32]:
        """An integer network's own output integers, (N, 9) int32."""
    def act(self, states: _States, auto_terminal: bool = False) -> npt.NDArray[np.int64] | int:
        """Greedy actions, (N,) int64 (an int for one state); null in terminal states if asked."""
    def quantize(
        self,
        quant: str,
        *,
        calibration_states: int = 4096,
        channel_scales: str = "wide",
        scenes: str = "authors",
        seed: int = 7,
    ) -> Model:
        """This float model quantized as `wdrq export --quant` does."""
    def export(self, path: _Path, **options: Any) -> dict[str, Any]:
        """Writes the model with `wdrq export`'s options as keywords; returns the report."""
    def __len__(self) -> int: ...

class EnvCore:
    """The simulator behind `wdrq.Env`."""

    def __init__(self, **simulation: Any) -> None: ...
    def reset(self, seed: int | None = None) -> tuple[npt.NDArray[np.float32], dict[str, Any]]: ...
    def step(
        self, action: int
    ) -> tuple[npt.NDArray[np.float32], float, bool, bool, dict[str, Any]]: ...
    def scene(self) -> dict[str, Any]: ...
    def map_bounds(self) -> tuple[tuple[float, float], tuple[float, float]]: ...
    @property
    def max_steps(self) -> int: ...

class VectorEnvCore:
    """The simulators behind `wdrq.VectorEnv`."""

    def __init__(self, num_envs: int, **simulation: Any) -> None: ...
    def reset(
        self, seed: int | None = None
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.uint64]]: ...
    def step(
        self, actions: npt.NDArray[np.int64]
    ) -> tuple[
        npt.NDArray[np.float32],
        npt.NDArray[np.float32],
        npt.NDArray[np.bool_],
        npt.NDArray[np.bool_],
        npt.NDArray[np.float32],
        npt.NDArray[np.uint64],
    ]: ...
    @property
    def num_envs(self) -> int: ...
    def map_bounds(self) -> tuple[tuple[float, float], tuple[float, float]]: ...

def evaluate(
    policy: Model | Callable[[npt.NDArray[np.float32]], Sequence[int] | npt.ArrayLike],
    episodes: int = 10000,
    *,
    seed: int = 1,
    threads: int | None = None,
    **simulation: Any,
) -> dict[str, Any]:
    """`wdrq eval --json`'s report for a Model or a batched callable policy."""

def train(
    out: _Path,
    *,
    progress: Callable[[dict[str, Any]], object] | None = None,
    progress_every: int = 1000,
    **options: Any,
) -> Model:
    """`wdrq train --out OUT` with the CLI's options as keywords; returns the model."""
