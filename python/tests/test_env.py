"""The Gymnasium side: check_env, registration, the vector env against single envs, and errors
that name the bad argument."""

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import quadgain

SETTINGS = [
    {"plant": "ideal", "task": "paper", "reward": "paper"},
    {"plant": "real", "task": "mix", "reward": "baseline_normalised"},
    {"plant": "ideal", "task": "paper", "reward": "paper", "env_config": {"rotor_tau_s": 0.05}},
]


@pytest.mark.parametrize("kw", SETTINGS, ids=lambda kw: f"{kw['plant']}-{kw['task']}")
def test_check_env_passes(kw):
    check_env(quadgain.QuadGainEnv(**kw), skip_render_check=True)


def test_make_finds_the_registered_env_and_its_vector_form():
    env = gymnasium.make("quadgain/QuadGain-v0", plant="real", task="mix", reward="baseline_normalised")
    obs, info = env.reset(seed=5)
    assert obs.shape == (6,) and info["seed"] == 5
    venv = gymnasium.make_vec("quadgain/QuadGain-v0", num_envs=3, vectorization_mode="vector_entry_point")
    assert isinstance(venv.unwrapped, quadgain.QuadGainVectorEnv)
    assert venv.reset(seed=1)[0].shape == (3, 6)


def test_the_baseline_reset_observation_is_spec_1_3s():
    # At reset the gains are the baseline's (a = 0): hover at (0, 0), reference (1, 1).
    obs, _ = quadgain.QuadGainEnv().reset(seed=0)
    assert obs[0] == 1.0 and obs[4] == 1.0
    # e_vx = Kpx·e_x (the outer loop's velocity command with zero velocity): 1.25·1.
    assert obs[1] == 1.25


def _single_envs_like(n, seed, steps, kw):
    """What n single envs give when stepped as the vector env steps them (same-step
    auto-reset, env i seeded seed + i, its k-th next episode seed + i + k·n)."""
    envs = [quadgain.QuadGainEnv(**kw) for _ in range(n)]
    next_seed = [seed + i for i in range(n)]
    obs = []
    for i, e in enumerate(envs):
        obs.append(e.reset(seed=next_seed[i])[0])
        next_seed[i] += n
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.5, 1.5, size=(steps, n, 6))
    out = []
    for t in range(steps):
        row = []
        for i, e in enumerate(envs):
            o, r, term, trunc, info = e.step(actions[t, i])
            final = o
            if term or trunc:
                o = e.reset(seed=next_seed[i])[0]
                next_seed[i] += n
            row.append((o, r, term, trunc, final))
        out.append(row)
    return actions, out


@pytest.mark.parametrize("kw", SETTINGS[:2], ids=["ideal-paper", "real-mix"])
def test_the_vector_env_equals_single_envs_bit_for_bit(kw):
    n, seed, steps = 3, 11, 700  # past the paper task's 600-step time-out: auto-resets happen
    actions, expected = _single_envs_like(n, seed, steps, kw)
    venv = quadgain.QuadGainVectorEnv(n, **kw)
    venv.reset(seed=seed)
    ended = 0
    for t in range(steps):
        obs, rew, term, trunc, info = venv.step(actions[t])
        for i in range(n):
            o, r, te, tr, final = expected[t][i]
            assert np.array_equal(obs[i], o), (t, i)
            assert rew[i] == r and term[i] == te and trunc[i] == tr, (t, i)
            if te or tr:
                ended += 1
                assert info["_final_obs"][i]
                assert np.array_equal(info["final_obs"][i], final)
    assert ended > 0, "the test must cross an auto-reset"


def test_bad_arguments_raise_naming_the_argument():
    with pytest.raises(ValueError, match="plant"):
        quadgain.QuadGainEnv(plant="moon")
    with pytest.raises(ValueError, match="reward"):
        quadgain.QuadGainEnv(task="paper", reward="baseline_normalised")
    with pytest.raises(ValueError, match="rotor_tau_s"):
        quadgain.QuadGainEnv(env_config={"rotor_tau_s": 7.0})
    with pytest.raises(ValueError, match="env_config"):
        quadgain.QuadGainEnv(env_config={"warp_drive": 1})
    with pytest.raises(ValueError, match="goal"):
        quadgain.QuadGainEnv(task="mix", reward="baseline_normalised", goal=(1.0, 2.0))
    with pytest.raises(ValueError, match="num_envs"):
        quadgain.QuadGainVectorEnv(0)
    env = quadgain.QuadGainEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(np.zeros(5))
    venv = quadgain.QuadGainVectorEnv(2)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="actions"):
        venv.step(np.zeros((3, 6)))
    with pytest.raises(ValueError, match="seed"):
        venv.reset(seed=[1, 2, 3])


def test_bad_seeds_and_env_config_values_raise_naming_them():
    env = quadgain.QuadGainEnv()
    for bad, kind in ((-1, ValueError), (2**64, ValueError), (True, TypeError), (1.5, TypeError)):
        with pytest.raises(kind, match="^seed: "):
            env.reset(seed=bad)
    assert env.reset(seed=np.uint64(7))[1]["seed"] == 7
    venv = quadgain.QuadGainVectorEnv(np.int64(3))
    with pytest.raises(ValueError, match=r"^seed\[0\]: -1 is out of range"):
        venv.reset(seed=[-1, 0, 1])
    with pytest.raises(TypeError, match=r"^seed\[1\]: expected an int, got float"):
        venv.reset(seed=[0, 1.5, 1])
    assert isinstance(venv.reset()[1]["seed"], int), "a drawn seed is reported"
    for bad, kind in ((-1, ValueError), (2**70, ValueError), (True, TypeError)):
        with pytest.raises(kind, match="^num_envs: "):
            quadgain.QuadGainVectorEnv(bad)
    # A NumPy scalar is its value; a wrong type or a non-finite number names the key.
    assert quadgain.QuadGainEnv(env_config={"mass_factor": np.float32(1.5)}).reset(seed=0)
    with pytest.raises(ValueError, match=r"^env_config: rotor_tau_s = nan is not finite$"):
        quadgain.QuadGainEnv(env_config={"rotor_tau_s": float("nan")})
    with pytest.raises(ValueError, match=r"^env_config: mass_factor: invalid type: string"):
        quadgain.QuadGainEnv(env_config={"mass_factor": "1.0"})
    with pytest.raises(TypeError, match=r"^env_config: wind_x_m_s: expected a number, got list"):
        quadgain.QuadGainEnv(env_config={"wind_x_m_s": [1.0]})
    # The goal is any two numbers; anything else names it.
    a, b = quadgain.QuadGainEnv(goal=[2, 1]), quadgain.QuadGainEnv(goal=(2.0, 1.0))
    assert np.array_equal(a.reset(seed=0)[0], b.reset(seed=0)[0])
    with pytest.raises(ValueError, match="^goal: 3 values"):
        quadgain.QuadGainEnv(goal=(1.0, 2.0, 3.0))


def test_the_native_vector_env_refuses_arrays_it_would_misread_or_cannot_write():
    """``_core.VecEnv`` reads and writes the caller's arrays in place, row by row: an array in
    another memory order, of another dtype or shape, read-only, or passed as two arguments is
    refused naming the argument, and nothing is written."""
    from quadgain import _core

    n = 3
    v = _core.VecEnv(n, '{"plant":"ideal","task":"paper","reward":"paper"}')
    seeds = np.arange(n, dtype=np.uint64)
    obs = np.zeros((n, 6))
    v.reset(seeds, obs)
    first = obs.copy()

    def outputs():
        return [np.zeros((n, 6)), np.zeros((n, 6)), np.zeros(n), np.zeros(n, bool), np.zeros(n, bool), np.zeros(n, np.uint8)]

    actions = np.zeros((n, 6))
    with pytest.raises(ValueError, match=r"^obs: not C-contiguous"):
        v.reset(seeds, np.zeros((n, 6), order="F"))
    with pytest.raises(ValueError, match=r"^actions: not C-contiguous"):
        v.step(np.asfortranarray(np.ones((n, 6))), *outputs())
    with pytest.raises(TypeError, match=r"^actions: expected a C-contiguous float64 array of shape \(3, 6\), got float32"):
        v.step(actions.astype(np.float32), *outputs())
    with pytest.raises(ValueError, match=r"^obs: expected a C-contiguous float64 array of shape \(3, 6\), got float64 of shape \[4, 3\]"):
        v.step(actions, np.zeros((4, 3)), *outputs()[1:])
    with pytest.raises(TypeError, match=r"^seeds: expected a NumPy array"):
        v.reset([0, 1, 2], obs)
    ro = np.zeros((n, 6))
    ro.setflags(write=False)
    with pytest.raises(ValueError, match=r"^obs: the array is read-only"):
        v.reset(seeds, ro)
    shared = outputs()
    shared[4] = shared[3]
    with pytest.raises(ValueError, match=r"^truncated: shares its memory with another argument"):
        v.step(actions, *shared)
    with pytest.raises(ValueError, match=r"^obs: shares its memory"):
        v.step(actions, actions, *outputs()[1:])
    # None of the refused calls stepped the envs: the next step is the first one.
    out = outputs()
    v.step(actions, *out)
    w = _core.VecEnv(n, '{"plant":"ideal","task":"paper","reward":"paper"}')
    w.reset(seeds, first)
    expected = outputs()
    w.step(actions, *expected)
    assert all(np.array_equal(a, b) for a, b in zip(out, expected))


def test_the_package_says_its_version_and_ships_its_type_hints():
    from importlib import resources
    from importlib.metadata import version

    assert quadgain.__version__ == version("quadgain")
    assert resources.files("quadgain").joinpath("py.typed").is_file()
