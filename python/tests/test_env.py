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
