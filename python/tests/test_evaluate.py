"""``quadgain.evaluate`` against ``quadgain-eval --json`` (the same dict, every float to the
last bit: JSON carries them exactly both ways), and ``load_checkpoint``: its parameters and a
``predict`` equal to the Rust forward pass."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import quadgain

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(os.environ.get("QUADGAIN_BIN_DIR", ROOT / "target" / "release"))

GAINS = [1.6, -0.2, 6.5, 14.0, 2.2, 9.0]


def _bin(name):
    path = BIN / name
    assert path.is_file(), f"{path} is missing: build with `cargo build --release --bins` (deploy/test.sh does)"
    return str(path)


def _eval_json(*args):
    out = subprocess.run(
        [_bin("quadgain-eval"), *args, "--json", "-"], check=True, capture_output=True, text=True, timeout=300
    )
    return json.loads(out.stdout)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A one-update paper run's checkpoint (seed 0), trained in-process by the Rust trainer."""
    out = tmp_path_factory.mktemp("ckpt")
    subprocess.run(
        [_bin("quadgain-train-inproc"), "--seeds", "0", "--total-timesteps", "6144", "--out-dir", str(out), "--quiet"],
        check=True,
        capture_output=True,
        timeout=300,
    )
    path = out / "seed0.ckpt"
    assert path.is_file()
    return path


def test_the_baseline_equals_quadgain_eval():
    assert quadgain.evaluate() == _eval_json("--baseline")


def test_static_gains_equal_quadgain_eval_on_both_plants():
    text = ",".join(str(g) for g in GAINS)
    for plant in ("ideal", "real"):
        assert quadgain.evaluate(GAINS, plant=plant) == _eval_json("--gains", text, "--plant", plant)


def test_a_checkpoint_equals_quadgain_eval(checkpoint):
    assert quadgain.evaluate(str(checkpoint)) == _eval_json("--checkpoint", str(checkpoint))


def test_predict_is_the_rust_forward_pass(checkpoint):
    # Flown through a Python callable, predict gives the checkpoint's own evaluation, bit for
    # bit (only the label differs).
    ckpt = quadgain.load_checkpoint(checkpoint)
    by_rust = quadgain.evaluate(checkpoint)
    by_python = quadgain.evaluate(ckpt.predict)
    assert by_python["controller"] == "callable"
    by_python["controller"] = by_rust["controller"]
    assert by_python == by_rust


def test_the_parameters_are_the_networks_in_torch_orientation(checkpoint):
    ckpt = quadgain.load_checkpoint(checkpoint)
    p = ckpt.params
    assert p["policy.w1"].shape == (64, 6) and p["policy.w3"].shape == (6, 64)
    assert p["value.w3"].shape == (1, 64) and p["policy.log_std"].shape == (6,)
    assert ckpt.flat_params.size == 9677 and ckpt.policy_version == 1
    obs = np.array([0.3, -0.2, 0.05, 0.01, 0.7, -0.1], dtype=np.float32)
    h1 = np.tanh(p["policy.w1"] @ obs + p["policy.b1"])
    h2 = np.tanh(p["policy.w2"] @ h1 + p["policy.b2"])
    mean = np.clip(p["policy.w3"] @ h2 + p["policy.b3"], -1, 1)
    # NumPy's float32 tanh rounds differently in the last bits from quadgain's.
    np.testing.assert_allclose(ckpt.predict(obs.astype(np.float64)), mean, atol=1e-5)
    assert ckpt.predict(np.stack([obs, obs]).astype(np.float64)).shape == (2, 6)


def test_bad_controllers_and_files_raise_naming_them(tmp_path, checkpoint):
    with pytest.raises(ValueError, match="controller"):
        quadgain.evaluate([1.0, 2.0])
    with pytest.raises(ValueError, match="controller"):
        quadgain.evaluate([9.0, -0.2, 6.5, 14.0, 2.2, 9.0])  # Kpx outside 0.5..2
    with pytest.raises(ValueError, match="controller"):
        quadgain.evaluate(lambda obs: np.zeros(5))
    with pytest.raises(ZeroDivisionError):
        quadgain.evaluate(lambda obs: 1 / 0)
    with pytest.raises(ValueError, match="plant"):
        quadgain.evaluate(plant="moon")
    damaged = tmp_path / "damaged.ckpt"
    data = bytearray(checkpoint.read_bytes())
    data[len(data) // 2] ^= 0xFF
    damaged.write_bytes(bytes(data))
    with pytest.raises(ValueError, match="damaged.ckpt"):
        quadgain.load_checkpoint(damaged)
    with pytest.raises(ValueError, match="damaged.ckpt"):
        quadgain.evaluate(damaged)


def _suite_json(checkpoint, plant):
    """quadgain-eval --suite on `plant` with the real plant's tuned files and the checkpoint:
    its controllers by label."""
    data = ROOT / "evaluation" / "data" / "real"
    doc = _eval_json(
        "--suite", "--plant", plant, "--static", str(data / "static.json"),
        "--schedule", str(data / "schedule.json"), "--checkpoint", str(checkpoint),
    )
    return {c["controller"]: c for c in doc["controllers"]}


@pytest.mark.parametrize("plant", ["ideal", "real"])
def test_the_suite_equals_quadgain_evals_entries(checkpoint, plant):
    expected = _suite_json(checkpoint, plant)
    assert quadgain.evaluate(suite=True, plant=plant) == expected["baseline"]
    assert quadgain.evaluate(checkpoint, suite=True, plant=plant) == expected["policy"]
    # The tuned static gains given as six gains: the same flights under the label "static".
    g = json.loads((ROOT / "evaluation" / "data" / "real" / "static.json").read_text())["gains"]
    gains = [g[k] for k in ("kpx", "kpvx", "kpth", "kpw", "kpy", "kpvy")]
    ours = quadgain.evaluate(gains, suite=True, plant=plant)
    assert ours["controller"] == "static"
    ours["controller"] = "tuned_static"
    assert ours == expected["tuned_static"]
    # A Python callable flown on the suite's threads: predict gives the policy's entry.
    ckpt = quadgain.load_checkpoint(checkpoint)
    by_python = quadgain.evaluate(ckpt.predict, suite=True, plant=plant)
    by_python["controller"] = "policy"
    assert by_python == expected["policy"]


def test_a_failing_callable_on_the_suite_raises_its_error():
    def bad(obs):
        raise KeyError("from the controller")

    with pytest.raises(KeyError, match="from the controller"):
        quadgain.evaluate(bad, suite=True)


def test_a_callable_with_state_sees_one_flight_at_a_time_on_this_thread():
    """The suite's flights of a Python controller are flown one after another on the calling
    thread, each after a call of the controller's ``reset``; the report is the stateless
    suite's."""
    import threading

    class Recorder:
        def __init__(self):
            self.resets = 0
            self.calls = 0
            self.threads = set()

        def reset(self):
            self.resets += 1

        def __call__(self, obs):
            self.calls += 1
            self.threads.add(threading.get_ident())
            return np.zeros(6)

    r = Recorder()
    got = quadgain.evaluate(r, plant="real", suite=True)
    assert got == quadgain.evaluate("baseline", plant="real", suite=True) | {"controller": "callable"}
    # 3 trajectories × 5 seeds, 32 held-out steps, 80 safety steps × 5 seeds (SPEC 5.4).
    assert r.resets == 3 * 5 + 32 + 80 * 5
    assert r.threads == {threading.get_ident()}
    with pytest.raises(ValueError, match=r"controller: the callable returned shape \(2, 3\), expected \(6,\)"):
        quadgain.evaluate(lambda o: np.zeros((2, 3)))
