"""FetchStack: N blocks to stack into a tower, built from Gymnasium-Robotics' Fetch robot."""
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import cli
import demos
import fetch_stack
import demo_file
import envs
import oe


def make(n, **kw):
    return gym.make(f"FetchStack{n}-v0", **kw)


@pytest.mark.parametrize("n", [1, 2, 3])
def test_passes_gymnasium_check_env(n):
    check_env(make(n).unwrapped, skip_render_check=True)


@pytest.mark.parametrize("n", [1, 2, 6])
def test_observation_generalises_pick_and_place_and_the_horizon_grows_with_n(n):
    env = make(n)
    obs, _ = env.reset(seed=0)
    assert obs["observation"].shape == (10 + 15 * n,)
    assert obs["achieved_goal"].shape == obs["desired_goal"].shape == (3 * n,)
    assert env.spec.max_episode_steps == 50 * n


def test_with_one_block_the_observation_equals_fetch_pick_and_place():
    pick = envs.make_env(oe.Config(env="FetchPickAndPlace", demos="none"))
    stack = make(1)
    pick.reset(seed=0)
    stack.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(15):                      # drive the PickAndPlace robot about, then copy its state
        pick.step(rng.uniform(-1, 1, 4).astype(np.float32))
    state = demo_file.get_sim_state(pick)
    goal = pick.unwrapped.goal
    a = demo_file.set_sim_state(pick, state, goal)
    b = demo_file.set_sim_state(stack, state, goal)
    np.testing.assert_allclose(b["observation"], a["observation"], atol=1e-9)
    np.testing.assert_allclose(b["achieved_goal"], a["achieved_goal"], atol=1e-12)


def test_the_goal_is_a_tower_one_block_height_per_level_on_the_table():
    env = make(4).unwrapped
    env.reset(seed=3)
    g = env.goal.reshape(4, 3)
    assert np.allclose(g[:, :2], g[0, :2])
    np.testing.assert_allclose(np.diff(g[:, 2]), 2 * fetch_stack.BLOCK_HALF)
    assert g[0, 2] == pytest.approx(env.height_offset)


@pytest.mark.parametrize("reward_type", ["sparse", "step"])
def test_compute_reward_agrees_with_is_success_and_is_vectorised(reward_type):
    n = 3
    env = make(n, reward_type=reward_type).unwrapped
    env.reset(seed=1)
    rng = np.random.default_rng(1)
    g = np.tile(env.goal, (200, 1))
    # each block either at its target (within 4 cm) or 6 cm or more away from it
    placed = rng.random((200, n)) < 0.6
    offset = rng.normal(size=(200, n, 3))
    offset /= np.linalg.norm(offset, axis=-1, keepdims=True)
    offset *= np.where(placed, 0.04, 0.06 + rng.random((200, n)) * 0.1)[..., None]
    ag = g + offset.reshape(200, 3 * n)
    r = env.compute_reward(ag, g, None)
    assert r.shape == (200,)
    success = np.array([env._is_success(a, b) for a, b in zip(ag, g)])
    if reward_type == "sparse":
        np.testing.assert_array_equal(r, success - 1.0)
    else:
        np.testing.assert_array_equal(r, -(~placed).sum(1))
        assert ((r == 0) == (success == 1)).all()


def test_step_reports_success_and_reward_of_the_current_state():
    env = make(2, reward_type="step")
    obs, _ = env.reset(seed=0)
    obs, r, _, _, info = env.step(np.zeros(4, np.float32))
    assert r == env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], None)
    assert info["is_success"] == float(r == 0)


@pytest.mark.parametrize("n", [2, 6])
def test_resets_never_overlap_blocks_the_tower_base_or_the_gripper(n):
    env = make(n).unwrapped
    for seed in range(100):
        obs, _ = env.reset(seed=seed)
        blocks = obs["achieved_goal"].reshape(n, 3)
        xy = blocks[:, :2]
        d = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(n)
        assert d.min() >= fetch_stack.MIN_SEPARATION
        assert np.linalg.norm(xy - env.goal[:2], axis=1).min() >= fetch_stack.MIN_SEPARATION
        assert np.linalg.norm(xy - env.initial_gripper_xpos[:2], axis=1).min() >= fetch_stack.MIN_GRIPPER_DISTANCE
        np.testing.assert_allclose(blocks[:, 2], env.height_offset)
        rot = obs["observation"][5 + 6 * n:5 + 9 * n]
        np.testing.assert_allclose(rot, 0.0, atol=1e-9)                # yaw (and all rotation) at identity


def test_seeded_resets_are_deterministic():
    a, b = make(3), make(3)
    for seed in (0, 1, 2):
        oa, _ = a.reset(seed=seed)
        ob, _ = b.reset(seed=seed)
        for k in oa:
            np.testing.assert_array_equal(oa[k], ob[k])


def test_a_reset_to_a_recorded_state_reproduces_the_recorded_observation():
    arrays, _ = demos.record("FetchStack2-v0", 2, seed=5)
    env = make(2)
    env.reset(seed=0)
    for e, t in [(0, 0), (0, 40), (1, 99), (1, 100)]:
        state = {k: arrays[k][e, t] for k in demos.STATE_KEYS}
        obs = demo_file.set_sim_state(env, state, arrays["desired_goal"][e, 0])
        np.testing.assert_allclose(obs["observation"], arrays["obs"][e, t], atol=1e-5)


@pytest.mark.parametrize("n", [2, 3])
def test_the_stacking_demonstrator_builds_at_least_95_percent_of_towers(n):
    _, meta = demos.record(f"FetchStack{n}-v0", 60, seed=321, keep_failures=True)
    assert meta["demonstrator_success_rate"] >= 0.95


def test_oe_knows_fetch_stack_by_short_names():
    assert envs.env_id("FetchStack") == "FetchStack2-v0"
    assert envs.env_id("FetchStack5") == "FetchStack5-v0"
    env = envs.make_env(oe.Config(env="FetchStack3", reward="step", demos="none"))
    assert env.unwrapped.n_blocks == 3 and env.unwrapped.reward_type == "step"


@pytest.mark.parametrize("reward_type, r_min", [("sparse", -1.0), ("step", -3.0)])
def test_the_critic_clips_its_targets_at_the_lowest_return_of_the_reward(reward_type, r_min):
    # the step reward gives down to -N per step, so returns reach -N/(1-gamma): clipping them at the
    # sparse reward's -1/(1-gamma) would give "no block placed" and "one placed" the same value
    cfg = oe.Config(env="FetchStack3", reward=reward_type, demos="none").resolved()
    env = envs.make_env(cfg)
    r = env.unwrapped.compute_reward(np.zeros(9), np.ones(9), None)
    assert r == envs.min_reward(env) == r_min
    agent = oe.Agent(cfg, envs.env_dims(env), envs.min_reward(env))
    assert agent.clip_return == pytest.approx(-r_min / (1 - cfg.gamma))


def test_play_reports_which_blocks_of_the_tower_end_up_in_place(tmp_path, capsys):
    run_dir = str(tmp_path / "run")
    assert cli.main(["--env", "FetchStack2", "--demos", "none", "--epochs", "1", "--cycles", "1",
                     "--optim-steps", "1", "--hidden", "8", "--layers", "1", "--test-episodes", "2",
                     "--no-progress", "--run-dir", run_dir]) == 0
    result = cli.play(run_dir, {"test_episodes": 4})
    assert result["episodes"] == 4 and len(result["blocks_in_place"]) == 2
    assert all(0 <= f <= 1 for f in result["blocks_in_place"])
    assert result["success"] <= min(result["blocks_in_place"])      # success = every block in place
    capsys.readouterr()
    assert cli.main(["--play", run_dir, "--test-episodes", "2"]) == 0
    assert "blocks in place at the end, bottom first: " in capsys.readouterr().out
