"""Hindsight Experience Replay: the episodic buffer relabels goals at sample time."""
import math

import numpy as np
import pytest

import oe


def random_episodes(E=6, T=5, do=3, dg=2, seed=0):
    rng = np.random.default_rng(seed)
    return {"o": rng.normal(size=(E, T + 1, do)).astype(np.float32),
            "ag": rng.integers(0, 3, size=(E, T + 1, dg)).astype(np.float32),
            "g": rng.integers(0, 3, size=(E, T, dg)).astype(np.float32),
            "u": rng.uniform(-1, 1, size=(E, T, 2)).astype(np.float32)}


def reward_fn(ag, g):
    return -np.any(ag != g, axis=-1).astype(np.float32)


def locate(data, batch):
    """(episode, t) of each sampled row, found from its observation (unique random floats)."""
    E, T1 = data["o"].shape[:2]
    flat = data["o"].reshape(E * T1, -1)
    idx = [int(np.flatnonzero((flat == row).all(1))[0]) for row in batch["o"]]
    return np.array(idx) // T1, np.array(idx) % T1


@pytest.mark.parametrize("strategy", ["final", "future", "none"])
def test_relabelled_rewards_equal_compute_reward_on_relabelled_goals(strategy):
    data = random_episodes()
    rng = np.random.default_rng(1)
    b = oe.sample_her_transitions(data, 6, 500, strategy, 4, reward_fn, rng)
    ep, t = locate(data, b)
    np.testing.assert_array_equal(b["r"], reward_fn(data["ag"][ep, t + 1], b["g"]))
    np.testing.assert_array_equal(b["o2"], data["o"][ep, t + 1])
    np.testing.assert_array_equal(b["u"], data["u"][ep, t])


def test_final_uses_exactly_the_last_achieved_goal_of_the_episode():
    data = random_episodes()
    data["g"][:] = 99.0                    # never an achieved goal: relabelled rows are obvious
    b = oe.sample_her_transitions(data, 6, 1000, "final", 4, reward_fn, np.random.default_rng(2))
    ep, _ = locate(data, b)
    relabelled = b["g"][:, 0] != 99.0
    np.testing.assert_array_equal(b["g"][relabelled], data["ag"][ep[relabelled], -1])
    assert abs(relabelled.mean() - 4 / 5) < 0.05          # relabelled with probability k/(k+1)


def test_k_infinite_relabels_every_row():
    """k/(k+1) -> 1 as k grows: k = inf (--demo-hindsight's k for R_D) replaces every goal."""
    data = random_episodes()
    data["g"][:] = 99.0
    b = oe.sample_her_transitions(data, 6, 1000, "final", math.inf, reward_fn, np.random.default_rng(5))
    ep, _ = locate(data, b)
    np.testing.assert_array_equal(b["g"], data["ag"][ep, -1])


def test_future_goals_come_from_the_same_episode_later_in_time():
    T = 20
    data = random_episodes(E=4, T=T)
    # achieved goals that name their own (episode, time), so each relabelled goal says where it came from
    data["ag"] = np.stack(np.meshgrid(np.arange(4), np.arange(T + 1), indexing="ij"), -1).astype(np.float32)
    data["g"][:] = -1.0
    b = oe.sample_her_transitions(data, 4, 2000, "future", 4, reward_fn, np.random.default_rng(3))
    ep, t = locate(data, b)
    relabelled = b["g"][:, 0] >= 0
    assert relabelled.any()
    np.testing.assert_array_equal(b["g"][relabelled, 0], ep[relabelled])
    assert (b["g"][relabelled, 1] > t[relabelled]).all() and (b["g"][relabelled, 1] <= T).all()
    # every later time step is used, the last one included
    assert set(np.unique(b["g"][relabelled, 1] - t[relabelled])) >= {1, T}


def test_no_her_keeps_every_original_goal():
    data = random_episodes()
    b = oe.sample_her_transitions(data, 6, 300, "none", 4, reward_fn, np.random.default_rng(4))
    ep, t = locate(data, b)
    np.testing.assert_array_equal(b["g"], data["g"][ep, t])


def test_buffer_stores_whole_episodes_and_overwrites_the_oldest_when_full():
    dims = {"o": 3, "g": 2, "u": 2, "T": 5}
    buf = oe.EpisodeBuffer(4, dims)
    data = random_episodes(E=6)
    buf.store({k: v[:3] for k, v in data.items()})
    buf.store({k: v[3:] for k, v in data.items()})
    assert buf.size == 4
    np.testing.assert_array_equal(buf.data["o"][0], data["o"][4])   # episodes 4, 5 replaced 0, 1
    np.testing.assert_array_equal(buf.data["o"][2], data["o"][2])
