"""`wdrq.Model`: Q-values and actions identical to the CLI's, formats, quantization, export."""

from __future__ import annotations

import json

import numpy as np
import pytest

import wdrq
from conftest import FIXTURES, MODEL_FIXTURES


def random_states(n: int, seed: int) -> np.ndarray:
    """States in and around the authors' map (robot anywhere, centres inside)."""
    rng = np.random.default_rng(seed)
    s = rng.uniform(-10.0, 10.0, size=(n, 8)).astype(np.float32)
    s[:, :2] *= 1.3
    return s


def safetensors_weights(path):
    """A safetensors file's tensor table and data, without its metadata (labels differ)."""
    raw = path.read_bytes()
    n = int.from_bytes(raw[:8], "little")
    table = json.loads(raw[8 : 8 + n])
    table.pop("__metadata__", None)
    return table, raw[8 + n :]


@pytest.mark.parametrize("path", MODEL_FIXTURES, ids=lambda p: p.name)
def test_q_values_and_actions_match_the_cli(path, cli, tmp_path):
    states = random_states(500, seed=len(path.name))
    csv = tmp_path / "states.csv"
    # repr of a float32 round-trips exactly through the CLI's f32 parser.
    csv.write_text("\n".join(",".join(repr(float(v)) for v in row) for row in states) + "\n")
    ref = json.loads(cli("q-values", "--model", str(path), "--states", str(csv), "--json"))
    model = wdrq.Model.load(path)
    assert model.format == ref["quant"]
    q = model.q_values(states)
    assert q.shape == (500, 9) and q.dtype == np.float32
    np.testing.assert_array_equal(q.view(np.uint32), np.array(ref["q_bits"], dtype=np.uint32))
    np.testing.assert_array_equal(model.act(states), np.array(ref["actions"]))
    if model.format == "f32":
        assert ref["q_integers"] is None
        with pytest.raises(wdrq.WdrqError, match="no output integers"):
            model.q_integers(states)
    else:
        np.testing.assert_array_equal(model.q_integers(states), np.array(ref["q_integers"]))


def test_single_state_and_batch_agree():
    model = wdrq.Model.load(FIXTURES / "dqn-i8a16o16.wdrq")
    states = random_states(7, seed=1)
    batch = model.q_values(states)
    for k, s in enumerate(states):
        np.testing.assert_array_equal(model.q_values(s), batch[k])
        assert model.act(s) == model.act(states)[k]
    # float64 and nested lists are converted, not refused.
    np.testing.assert_array_equal(model.q_values(states.astype(np.float64).tolist()), batch)


def test_header_scene_and_bytes_round_trip():
    path = FIXTURES / "dqn-f32.wdrq"
    model = wdrq.Model.load(path)
    assert model.to_bytes() == path.read_bytes()
    again = wdrq.Model.from_bytes(model.to_bytes())
    assert again.model_id == model.model_id
    header = model.header_dict
    assert header["quant"] == "F32"
    assert header["arch"] == {"inputs": 8, "hidden1": 150, "hidden2": 150, "outputs": 9}
    assert model.scene == {
        "bounds": {"lo": [-10.0, -10.0], "hi": [10.0, 10.0]},
        "goal": {"center": [6.0, 5.0], "radius": 2.0},
        "obstacles": [
            {"Circle": {"center": [-3.5, 0.0], "radius": 2.0}},
            {"Circle": {"center": [3.5, 0.0], "radius": 2.0}},
        ],
    }
    wide = wdrq.Model.load(FIXTURES / "dqn-i8a16o16.wdrq").header_dict
    assert wide["quant"] == {"Int8WideOutput": {"activation_bits": 16}}
    assert model.shape == (8, 9)
    assert model.format in wdrq.FORMATS


def test_auto_terminal_gives_the_null_action_in_the_goal():
    model = wdrq.Model.load(FIXTURES / "dqn-f32.wdrq")
    goal = np.array([[3.0, 2.0, 3.0, 2.0, -5.0, -5.0, 5.0, -5.0]], dtype=np.float32)
    assert model.act(goal, auto_terminal=True)[0] == wdrq.NULL_ACTION
    assert model.act(goal)[0] != wdrq.NULL_ACTION
    far = goal.copy()
    far[0, 0] = 1e6
    with pytest.raises(wdrq.WdrqError, match="row 0"):
        model.act(far, auto_terminal=True)


def test_quantize_matches_cli_export(cli, tmp_path):
    src = FIXTURES / "dqn-f32.wdrq"
    out = tmp_path / "cli.wdrq"
    cli("export", "--model", str(src), "--quant", "i8a16o16", "--calibration-states", "512", "--out", str(out))
    q = wdrq.Model.load(src).quantize("i8a16o16", calibration_states=512)
    assert q.to_bytes() == out.read_bytes()
    assert q.format == "i8a16o16"
    assert q.quantization["calibration_states"] == 512
    with pytest.raises(wdrq.WdrqError, match="only a float model"):
        q.quantize("i8")


def test_export_formats(tmp_path):
    model = wdrq.Model.load(FIXTURES / "dqn-f32.wdrq")
    plain = model.export(tmp_path / "same.wdrq")
    assert (tmp_path / "same.wdrq").read_bytes() == model.to_bytes() and plain["bytes"] == len(model)
    report = model.export(tmp_path / "m.wdrq", quant="i16", calibration_states=256)
    assert report["quant"] == "i16" and wdrq.Model.load(tmp_path / "m.wdrq").format == "i16"
    c = model.export(tmp_path / "model.c", format="c", c_symbol="my_model")
    assert c["format"] == "c" and "my_model" in (tmp_path / "model.h").read_text()
    model.export(tmp_path / "m.safetensors", format="safetensors")
    back = wdrq.Model.import_safetensors(tmp_path / "m.safetensors", preset="wdrq")
    np.testing.assert_array_equal(back.q_values(random_states(50, 3)), model.q_values(random_states(50, 3)))
    # The weights are byte-identical (the fixture's older format version aside).
    back.export(tmp_path / "again.safetensors", format="safetensors")
    assert safetensors_weights(tmp_path / "again.safetensors") == safetensors_weights(tmp_path / "m.safetensors")


def test_from_arrays_with_a_permutation_and_a_dueling_head():
    rng = np.random.default_rng(5)
    w1, b1 = rng.normal(0, 0.3, (150, 8)), rng.normal(0, 0.1, 150)
    w2, b2 = rng.normal(0, 0.1, (150, 150)), rng.normal(0, 0.1, 150)
    wv, bv = rng.normal(0, 0.1, (1, 150)), rng.normal(0, 0.1, 1)
    wa, ba = rng.normal(0, 0.1, (8, 150)), rng.normal(0, 0.1, 8)
    tensors = {
        "l1.weight": w1, "l1.bias": b1, "l2.weight": w2, "l2.bias": b2,
        "v.weight": wv, "v.bias": bv, "a.weight": wa, "a.bias": ba,
    }
    # The file's output i is our move (i + 3) % 8; inputs are raw metres.
    order = ",".join(str((i + 3) % 8) for i in range(8))
    model = wdrq.Model.from_arrays(
        tensors, layers="l1,l2,unused", dueling="v,a", output_order=order, input="raw"
    )
    states = random_states(64, 9).astype(np.float64)
    h = np.maximum(states @ w1.T + b1, 0)
    h = np.maximum(h @ w2.T + b2, 0)
    adv = h @ wa.T + ba
    q_file = (h @ wv.T + bv) + adv - adv.mean(axis=1, keepdims=True)
    expected = np.zeros((64, 9))
    for i in range(8):
        expected[:, (i + 3) % 8] = q_file[:, i]
    got = model.q_values(states)
    np.testing.assert_allclose(got[:, :8], expected[:, :8], rtol=1e-4, atol=1e-4)
    assert np.all(got[:, 8] == 0.0)


def test_finite_but_absurd_header_values_raise():
    """policy-core's load-time validation: a CRC-valid file whose input scale would overflow."""
    import struct
    import zlib

    raw = bytearray((FIXTURES / "dqn-f32.wdrq").read_bytes())
    scales = struct.pack("<f", 0.1) * 8  # the fixture's norm_scale
    at = raw.find(scales)
    assert at > 0
    raw[at + 12 : at + 16] = struct.pack("<f", 3e38)
    n = int.from_bytes(raw[6:10], "little")
    raw[10 + n : 14 + n] = zlib.crc32(bytes(raw[10 : 10 + n])).to_bytes(4, "little")
    with pytest.raises(wdrq.WdrqError, match=r"norm_scale\[3\] = 3e38.*must not exceed 1e6"):
        wdrq.Model.from_bytes(bytes(raw))


def test_bad_inputs_raise(tmp_path):
    with pytest.raises(wdrq.WdrqError, match="missing.wdrq"):
        wdrq.Model.load(tmp_path / "missing.wdrq")
    bad = bytearray((FIXTURES / "dqn-f32.wdrq").read_bytes())
    bad[100] ^= 0xFF
    with pytest.raises(wdrq.WdrqError):
        wdrq.Model.from_bytes(bytes(bad))
    with pytest.raises(wdrq.WdrqError):
        wdrq.Model.from_bytes(b"not a model")
    model = wdrq.Model.load(FIXTURES / "dqn-f32.wdrq")
    with pytest.raises(wdrq.WdrqError, match=r"shape \(N, 8\)"):
        model.q_values(np.zeros((3, 7), np.float32))
    with pytest.raises(wdrq.WdrqError, match="not-a-format"):
        model.quantize("not-a-format")
    with pytest.raises(wdrq.WdrqError, match="unexpected argument|--no-such-flag"):
        model.export(tmp_path / "x.wdrq", quant="i8", no_such_flag=3)
    with pytest.raises(wdrq.WdrqError, match="missing"):
        wdrq.Model.from_arrays({"fc1.weight": np.zeros((150, 8))}, preset="authors")
    with pytest.raises(wdrq.WdrqError, match="non-finite|NaN|finite"):
        rng = np.random.default_rng(0)
        t = {
            "fc1.weight": rng.normal(size=(150, 8)), "fc1.bias": np.zeros(150),
            "fc2.weight": rng.normal(size=(150, 150)), "fc2.bias": np.zeros(150),
            "fc3.weight": rng.normal(size=(9, 150)), "fc3.bias": np.zeros(9),
        }
        t["fc2.bias"][3] = np.nan
        wdrq.Model.from_arrays(t, preset="authors")
