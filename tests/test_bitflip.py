"""BitFlip is the HER paper's toy as a Gymnasium goal env."""
import gymnasium as gym
import numpy as np
from gymnasium.utils.env_checker import check_env

import bitflip  # noqa: F401


def make(n, discrete=False):
    return gym.make("BitFlip-v0", n_bits=n, discrete=discrete, max_episode_steps=n)


def test_passes_gymnasium_check_env_with_discrete_and_with_continuous_actions():
    check_env(make(8, discrete=True).unwrapped, skip_render_check=True)
    check_env(make(8, discrete=False).unwrapped, skip_render_check=True)


def test_a_discrete_action_flips_its_bit_and_action_n_flips_none():
    env = make(5, discrete=True).unwrapped
    assert env.action_space.n == 6
    obs, _ = env.reset(seed=1)
    obs2, *_ = env.step(3)
    assert np.flatnonzero(obs2["observation"] != obs["observation"]).tolist() == [3]
    obs3, *_ = env.step(np.array([5.0], np.float32))        # as oe.py passes it: the index in a 1-array
    np.testing.assert_array_equal(obs3["observation"], obs2["observation"])


def test_horizon_is_n_and_success_is_reported():
    env = make(6)
    env.reset(seed=0)
    for _ in range(6):
        _, _, terminated, truncated, info = env.step(env.action_space.sample())
        assert "is_success" in info
        assert not terminated
    assert truncated


def test_argmax_flips_one_bit_and_the_last_option_flips_none():
    env = make(5).unwrapped
    obs, _ = env.reset(seed=1)
    a = -np.ones(6, np.float32)
    a[2] = 1.0
    obs2, *_ = env.step(a)
    assert np.flatnonzero(obs2["observation"] != obs["observation"]).tolist() == [2]
    a = -np.ones(6, np.float32)
    a[5] = 0.5
    obs3, *_ = env.step(a)
    np.testing.assert_array_equal(obs3["observation"], obs2["observation"])


def test_reward_is_minus_one_until_state_equals_goal_and_is_vectorised():
    env = make(4).unwrapped
    ag = np.array([[0, 1, 0, 1], [1, 1, 1, 1], [0, 0, 0, 0]], np.float32)
    g = np.array([[0, 1, 0, 1], [1, 1, 1, 0], [0, 0, 0, 0]], np.float32)
    np.testing.assert_array_equal(env.compute_reward(ag, g, None), [0.0, -1.0, 0.0])


def test_reaching_the_goal_gives_reward_zero_and_success():
    env = make(4).unwrapped
    obs, _ = env.reset(seed=3)
    for i in np.flatnonzero(obs["observation"] != obs["desired_goal"]):
        a = -np.ones(5, np.float32)
        a[i] = 1.0
        obs, r, _, _, info = env.step(a)
    assert r == 0.0 and info["is_success"] == 1.0
