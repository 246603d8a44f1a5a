"""Benchmarks of the Python package against Python peers, in one run on one machine.

1. Environment steps a second: `wdrq.Env` and `wdrq.VectorEnv` against `PurePythonEnv`, a
   plain Gymnasium implementation of the same environment (the authors' scene generator, the
   dynamics x' = x + u + w, the paper's smoothed reward, the same termination), written the way
   a researcher would write it, with numpy's Generator for the noise.
2. `Model.q_values` on 1e4 states against onnxruntime (and torch when installed) running the
   same float network (weights exported by `Model.export(format="safetensors")`).

Run it with `cargo xtask python --bench` (a release build in a fresh venv with onnxruntime),
or `python python/bench/bench.py` where wdrq, onnx and onnxruntime are installed. Prints a
table and, with --json, one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

import gymnasium
import numpy as np
from gymnasium import spaces

import wdrq

ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "fixtures" / "dqn-f32.wdrq"


class PurePythonEnv(gymnasium.Env):
    """The evaluator's environment in pure Python (the peer; same law, not the same stream)."""

    LO, HI, RADIUS, OFFSET = -10.0, 10.0, 2.0, 7.0
    R_TRAVEL, R_GOAL, R_OBS, DELTA = -0.001, 1.0, -1.0, 0.1
    MOVES = [(math.cos(k * math.pi / 4), math.sin(k * math.pi / 4)) for k in range(8)] + [(0.0, 0.0)]

    def __init__(self, noise_cov: float = 0.15, lam: float = 20.0, max_steps: int = 50):
        self.std = math.sqrt(noise_cov)
        self.lam = lam
        self.max_steps = max_steps
        self.observation_space = spaces.Box(-np.inf, np.inf, (8,), np.float32)
        self.action_space = spaces.Discrete(9)

    def _uniform(self, lo, hi):
        return lo + (hi - lo) * self.np_random.random()

    def _sample(self):
        while True:
            c1 = (self._uniform(-8.0, 1.0), self._uniform(-8.0, 8.0))
            self.obstacles = [c1, (c1[0] + self.OFFSET, c1[1])]
            start = (self._uniform(self.LO, self.HI), self._uniform(self.LO, self.HI))
            if any(math.dist(start, c) < self.RADIUS for c in self.obstacles):
                continue
            for _ in range(10_000):
                g = (self._uniform(self.LO, self.HI), self._uniform(self.LO, self.HI))
                if math.dist(g, start) <= self.lam and all(
                    math.dist(g, c) > 2 * self.RADIUS for c in self.obstacles
                ):
                    self.goal = g
                    self.pos = start
                    return

    def _state(self):
        (ox1, oy1), (ox2, oy2) = self.obstacles
        return np.array([*self.pos, *self.goal, ox1, oy1, ox2, oy2], dtype=np.float32)

    def _region(self, p):
        x, y = p
        if not (self.LO <= x <= self.HI and self.LO <= y <= self.HI):
            return "collision"
        if any(math.dist(p, c) <= self.RADIUS for c in self.obstacles):
            return "collision"
        if math.dist(p, self.goal) <= self.RADIUS:
            return "goal"
        return "free"

    def _reward(self, p):
        t = lambda d: 1.0 + math.tanh(d / self.DELTA)  # noqa: E731
        x, y = p
        goal = 0.5 * self.R_GOAL * t(self.RADIUS - math.dist(p, self.goal))
        border = 0.5 * self.R_OBS * (t(self.LO - x) + t(x - self.HI) + t(self.LO - y) + t(y - self.HI))
        obs = 0.5 * self.R_OBS * sum(t(self.RADIUS - math.dist(p, c)) for c in self.obstacles)
        return self.R_TRAVEL + goal + border + obs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._sample()
        self.steps = 0
        return self._state(), {}

    def step(self, action):
        ux, uy = self.MOVES[int(action)]
        wx, wy = self.np_random.normal(0.0, self.std, 2)
        self.pos = (self.pos[0] + ux + wx, self.pos[1] + uy + wy)
        self.steps += 1
        region = self._region(self.pos)
        terminated = region != "free"
        truncated = not terminated and self.steps >= self.max_steps
        return self._state(), self._reward(self.pos), terminated, truncated, {"region": region}


def steps_per_second(env, steps: int) -> float:
    actions = np.random.default_rng(0).integers(0, 8, steps)
    env.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            env.reset()
    return steps / (time.perf_counter() - start)


def vector_steps_per_second(env, calls: int) -> float:
    actions = np.random.default_rng(0).integers(0, 8, (calls, env.num_envs))
    env.reset(seed=0)
    start = time.perf_counter()
    for a in actions:
        env.step(a)
    return calls * env.num_envs / (time.perf_counter() - start)


def best_of(f, repeats: int) -> float:
    """The shortest of `repeats` timed calls, in seconds."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        f()
        times.append(time.perf_counter() - start)
    return min(times)


def safetensors_tensors(path: Path) -> dict[str, np.ndarray]:
    raw = path.read_bytes()
    n = int.from_bytes(raw[:8], "little")
    table = json.loads(raw[8 : 8 + n])
    table.pop("__metadata__", None)
    data = raw[8 + n :]
    return {
        name: np.frombuffer(data[t["data_offsets"][0] : t["data_offsets"][1]], dtype=np.float32).reshape(t["shape"])
        for name, t in table.items()
    }


def onnx_model(model: wdrq.Model, tmp: Path) -> bytes:
    """The model's float network as an ONNX graph: normalisation, then Gemm/Relu x 3."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    model.export(tmp / "net.safetensors", format="safetensors")
    t = safetensors_tensors(tmp / "net.safetensors")
    header = model.header_dict
    offset = np.array(header["norm_offset"], dtype=np.float32)
    scale = np.array(header["norm_scale"], dtype=np.float32)
    inits = [numpy_helper.from_array(offset, "offset"), numpy_helper.from_array(scale, "scale")]
    for name, array in t.items():
        inits.append(numpy_helper.from_array(np.ascontiguousarray(array), name))
    nodes = [
        helper.make_node("Sub", ["x", "offset"], ["x0"]),
        helper.make_node("Mul", ["x0", "scale"], ["n"]),
        helper.make_node("Gemm", ["n", "fc1.weight", "fc1.bias"], ["h1"], transB=1),
        helper.make_node("Relu", ["h1"], ["a1"]),
        helper.make_node("Gemm", ["a1", "fc2.weight", "fc2.bias"], ["h2"], transB=1),
        helper.make_node("Relu", ["h2"], ["a2"]),
        helper.make_node("Gemm", ["a2", "fc3.weight", "fc3.bias"], ["q"], transB=1),
    ]
    graph = helper.make_graph(
        nodes,
        "wdrq",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, ["N", 8])],
        [helper.make_tensor_value_info("q", TensorProto.FLOAT, ["N", 9])],
        inits,
    )
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    onnx.checker.check_model(m)
    return m.SerializeToString()


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} logical CPUs, Python {platform.python_version()}, numpy {np.__version__}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scale", type=float, default=1.0, help="scale the workloads (1 = the README's)")
    parser.add_argument("--json", action="store_true", help="also print one JSON line")
    args = parser.parse_args()
    k = max(args.scale, 0.01)
    out: dict[str, float | str | None] = {"machine": machine()}

    out["python_env_steps_per_s"] = steps_per_second(PurePythonEnv(), int(20_000 * k))
    out["wdrq_env_steps_per_s"] = steps_per_second(wdrq.Env(), int(100_000 * k))
    for n in (64, 1024):
        out[f"wdrq_vector_env_{n}_steps_per_s"] = vector_steps_per_second(wdrq.VectorEnv(n), max(int(200_000 * k / n), 10))
    sync = gymnasium.vector.SyncVectorEnv([PurePythonEnv for _ in range(64)])
    out["python_sync_vector_env_64_steps_per_s"] = vector_steps_per_second(sync, max(int(20_000 * k / 64), 5))

    model = wdrq.Model.load(MODEL)
    states = np.random.default_rng(1).uniform(-10, 10, (10_000, 8)).astype(np.float32)
    repeats = max(int(20 * k), 3)
    ours = model.q_values(states)
    out["wdrq_q_values_1e4_ms"] = 1e3 * best_of(lambda: model.q_values(states), repeats)
    out["onnxruntime_q_values_1e4_ms"] = None
    out["torch_q_values_1e4_ms"] = None
    try:
        import tempfile

        import onnxruntime as ort

        with tempfile.TemporaryDirectory() as tmp:
            graph = onnx_model(model, Path(tmp))
        session = ort.InferenceSession(graph, providers=["CPUExecutionProvider"])
        theirs = session.run(None, {"x": states})[0]
        out["onnxruntime_max_abs_diff"] = float(np.max(np.abs(theirs - ours)))
        out["onnxruntime_version"] = ort.__version__
        out["onnxruntime_q_values_1e4_ms"] = 1e3 * best_of(lambda: session.run(None, {"x": states}), repeats)
    except ImportError as e:
        print(f"note: onnxruntime peer skipped ({e})", file=sys.stderr)
    try:
        import torch

        t = {name: torch.from_numpy(np.ascontiguousarray(v)) for name, v in safetensors_tensors_of(model).items()}
        header = model.header_dict
        offset = torch.tensor(header["norm_offset"])
        scale = torch.tensor(header["norm_scale"])
        x = torch.from_numpy(states)

        def forward():
            with torch.inference_mode():
                n = (x - offset) * scale
                h = torch.relu(torch.nn.functional.linear(n, t["fc1.weight"], t["fc1.bias"]))
                h = torch.relu(torch.nn.functional.linear(h, t["fc2.weight"], t["fc2.bias"]))
                return torch.nn.functional.linear(h, t["fc3.weight"], t["fc3.bias"])

        out["torch_max_abs_diff"] = float(np.max(np.abs(forward().numpy() - ours)))
        out["torch_version"] = torch.__version__
        out["torch_threads"] = torch.get_num_threads()
        out["torch_q_values_1e4_ms"] = 1e3 * best_of(forward, repeats)
    except ImportError:
        pass

    rows = [
        ("pure-Python Gymnasium env, steps/s", out["python_env_steps_per_s"]),
        ("wdrq.Env, steps/s", out["wdrq_env_steps_per_s"]),
        ("wdrq.VectorEnv(64), steps/s", out["wdrq_vector_env_64_steps_per_s"]),
        ("wdrq.VectorEnv(1024), steps/s", out["wdrq_vector_env_1024_steps_per_s"]),
        ("Gymnasium SyncVectorEnv(64) of the Python env, steps/s", out["python_sync_vector_env_64_steps_per_s"]),
        ("Model.q_values, 1e4 states, ms", out["wdrq_q_values_1e4_ms"]),
        ("onnxruntime, same network, 1e4 states, ms", out["onnxruntime_q_values_1e4_ms"]),
        ("torch, same network, 1e4 states, ms", out["torch_q_values_1e4_ms"]),
    ]
    print(f"machine: {out['machine']}")
    for name, value in rows:
        print(f"  {name:<58} {'-' if value is None else f'{value:,.1f}'}")
    py = out["python_env_steps_per_s"]
    print(f"  VectorEnv(64) / pure-Python env: {out['wdrq_vector_env_64_steps_per_s'] / py:.1f}x (target >= 20x)")
    print(f"  wdrq.Env / pure-Python env: {out['wdrq_env_steps_per_s'] / py:.1f}x")
    if out["onnxruntime_q_values_1e4_ms"]:
        ratio = out["onnxruntime_q_values_1e4_ms"] / out["wdrq_q_values_1e4_ms"]
        print(f"  q_values speed / onnxruntime: {ratio:.2f}x (target >= 1x); max |dQ| {out['onnxruntime_max_abs_diff']:.2e}")
    if args.json:
        print(json.dumps(out))


def safetensors_tensors_of(model: wdrq.Model) -> dict[str, np.ndarray]:
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        model.export(Path(tmp) / "net.safetensors", format="safetensors")
        return safetensors_tensors(Path(tmp) / "net.safetensors")


if __name__ == "__main__":
    main()
