"""`wdrq.evaluate` against `wdrq eval`, and `wdrq.train` with progress, stop and resume."""

from __future__ import annotations

import json
import os
import signal
import threading

import numpy as np
import pytest

import wdrq
from conftest import FIXTURES

MODEL = FIXTURES / "dqn-i8a16o16.wdrq"


def test_evaluate_equals_the_cli(cli):
    ref = json.loads(cli("eval", "--model", str(MODEL), "--episodes", "3000", "--noise", "laplace:0.15", "--json"))
    got = wdrq.evaluate(wdrq.Model.load(MODEL), 3000, noise="laplace:0.15")
    assert got["report"] == ref["report"]
    assert got["quant"] == ref["quant"] == "i8a16o16"


def test_a_callable_gives_the_models_report():
    model = wdrq.Model.load(MODEL)
    calls = []

    def policy(states):
        calls.append(len(states))
        return model.act(states)

    via_callable = wdrq.evaluate(policy, 500, seed=2)
    assert via_callable["report"] == wdrq.evaluate(model, 500, seed=2)["report"]
    assert via_callable["model"] == "<callable>" and max(calls) <= 64


def test_callable_errors_propagate():
    def broken(states):
        raise RuntimeError("policy exploded")

    with pytest.raises(RuntimeError, match="policy exploded"):
        wdrq.evaluate(broken, 100)
    with pytest.raises(wdrq.WdrqError, match="returned 1 actions"):
        wdrq.evaluate(lambda s: [0], 100)
    with pytest.raises(wdrq.WdrqError, match="not in 0..9"):
        wdrq.evaluate(lambda s: np.full(len(s), 12), 100)
    with pytest.raises(TypeError):
        wdrq.evaluate(42, 100)
    with pytest.raises(wdrq.WdrqError, match="episodes"):
        wdrq.evaluate(wdrq.Model.load(MODEL), 0)


TINY = dict(steps=400, eval_episodes=50, recipe="paper", algo="dqn", warmup=100, batch=16)


def test_train_returns_the_model_and_reports_progress(tmp_path):
    seen = []
    out = tmp_path / "m.wdrq"
    model = wdrq.train(out, progress=seen.append, progress_every=100, **TINY)
    assert model.path == out and model.format == "f32"
    assert [p["step"] for p in seen] == [100, 200, 300, 400]
    assert all(p["steps"] == 400 for p in seen)
    summary = json.loads(out.with_suffix(".json").read_text())
    assert summary["steps"] == 400 and not out.with_suffix(".ckpt").exists()


def test_an_exception_in_progress_stops_and_keeps_the_checkpoint(tmp_path):
    out = tmp_path / "m.wdrq"

    def stop_at_200(p):
        if p["step"] >= 200:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as stopped:
        wdrq.train(out, progress=stop_at_200, progress_every=100, **TINY)
    assert out.with_suffix(".ckpt").exists() and not out.exists()
    assert "checkpoint kept" in "".join(getattr(stopped.value, "__notes__", []))
    resumed = wdrq.train(out, resume=True, **TINY)
    fresh = wdrq.train(tmp_path / "fresh.wdrq", **TINY)
    # Resume continues exactly where the run stopped.
    np.testing.assert_array_equal(
        resumed.q_values(np.zeros((4, 8), np.float32)), fresh.q_values(np.zeros((4, 8), np.float32))
    )


def test_ctrl_c_stops_cleanly_and_keeps_the_checkpoint(tmp_path):
    out = tmp_path / "long.wdrq"
    timers = []

    def interrupt_soon(p):
        # A real SIGINT from another thread, as a terminal's Ctrl-C arrives.
        if not timers:
            timers.append(threading.Timer(0.2, os.kill, (os.getpid(), signal.SIGINT)))
            timers[0].start()

    # A process a non-interactive shell starts in the background inherits SIGINT as ignored,
    # and Python then installs no KeyboardInterrupt handler: the signal would be lost and the
    # 10-million-step run would go on for hours. Install Python's own handler, as an
    # interactive start has it, for this test only.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with pytest.raises(KeyboardInterrupt):
            wdrq.train(out, progress=interrupt_soon, progress_every=50, **{**TINY, "steps": 10_000_000})
    finally:
        signal.signal(signal.SIGINT, previous)
    assert out.with_suffix(".ckpt").exists() and not out.exists()


def test_train_refuses_bad_options(tmp_path):
    with pytest.raises(wdrq.WdrqError, match="no-such-option"):
        wdrq.train(tmp_path / "m.wdrq", no_such_option=1)
    with pytest.raises(wdrq.WdrqError, match="steps"):
        wdrq.train(tmp_path / "m.wdrq", steps="many")
