"""DDPG's parts: normaliser, critic target, losses, and the config every part reads."""
import ast
import dataclasses
import os

import numpy as np
import pytest
import torch

import cli
import envs
import errors
import oe

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_normaliser_matches_numpy_mean_and_std():
    rng = np.random.default_rng(0)
    x = rng.normal(3.0, 2.0, size=(1000, 4))
    norm = oe.Normalizer(4, eps=0.01, clip=100.0)
    for chunk in np.array_split(x, 7):
        norm.update(chunk)
    np.testing.assert_allclose(norm.mean, x.mean(0), rtol=1e-5)
    np.testing.assert_allclose(norm.std, x.std(0), rtol=1e-4)
    out = norm(torch.tensor(x, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(out, (x - x.mean(0)) / x.std(0), atol=1e-4)


def test_normaliser_clips_and_bounds_the_std_below():
    norm = oe.Normalizer(2, eps=0.01, clip=5.0)
    norm.update(np.ones((10, 2)))                   # zero variance
    assert np.allclose(norm.std, 0.01)
    assert norm(torch.tensor([[100.0, -100.0]])).tolist() == [[5.0, -5.0]]


def test_critic_target_stays_inside_the_clip_range():
    gamma = 0.98
    clip = 1 / (1 - gamma)
    r = -torch.randint(0, 2, (1000,)).float()
    q_next = torch.empty(1000).uniform_(-200, 200)
    y = oe.critic_target(r, q_next, gamma, clip)
    assert y.min() >= -clip and y.max() <= 0.0
    inside = ((r + gamma * q_next) > -clip) & ((r + gamma * q_next) < 0)
    torch.testing.assert_close(y[inside], (r + gamma * q_next)[inside])


def test_defaults_are_the_papers():
    cfg = oe.Config(env="BitFlip", demos="none").resolved()
    assert (cfg.hidden, cfg.layers, cfg.lr_actor, cfg.lr_critic) == (256, 3, 1e-3, 1e-3)
    assert (cfg.gamma, cfg.polyak, cfg.batch_size, cfg.random_eps, cfg.noise_eps) == (0.98, 0.95, 256, 0.3, 0.2)
    demo = oe.Config(env="FetchPickAndPlace", demos="x.npz").resolved()
    assert (demo.batch_size, demo.demo_rows, demo.lambda1, demo.lambda2) == (1024, 128, 0.001, 1 / 128)


def test_every_config_field_is_read_by_the_code():
    """No dead flags: each field is read as an attribute somewhere outside the Config class."""
    read = set()
    for name in ("oe.py", "envs.py", "demos.py"):
        tree = ast.parse(open(os.path.join(ROOT, name)).read())
        for node in ast.walk(tree):
            if isinstance(node, ast.ClassDef) and node.name == "Config":
                node.body = [n for n in node.body if not isinstance(n, ast.AnnAssign)]
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute):
                read.add(node.attr)
    unread = [f.name for f in dataclasses.fields(oe.Config) if f.name not in read]
    assert unread == []


def test_every_config_field_has_a_flag_with_help():
    parser = cli.build_parser()
    flags = {a.dest: a for a in parser._actions}
    for f in dataclasses.fields(oe.Config):
        assert f.name in flags and flags[f.name].help


def test_acting_computes_the_torch_actor_on_its_current_parameters():
    """Agent.act runs the actor in numpy (speed); it must stay the same function as the actor
    through optimisation steps and checkpoint loads."""
    cfg = oe.Config(env="FetchReach", demos="none", hidden=16, layers=2, batch_size=8).resolved()
    dims = {"o": 10, "g": 3, "u": 4, "T": 5}
    agent, rng = oe.Agent(cfg, dims, envs.SPARSE_MIN_REWARD), np.random.default_rng(0)
    o, g = rng.normal(size=(3, 10)).astype(np.float32) * 5, rng.normal(size=(3, 3)).astype(np.float32)

    def torch_actor():
        with torch.no_grad():
            return agent.actor(agent.inputs(o, g)).numpy()

    def check():
        np.testing.assert_allclose(agent.act(o, g, explore=False, rng=rng), torch_actor(), atol=1e-6)

    check()
    agent.update_normalizer({"o": rng.normal(size=(50, 10)) * 3, "g": rng.normal(size=(50, 3))})
    batch = {"o": rng.normal(size=(8, 10)).astype(np.float32), "g": rng.normal(size=(8, 3)).astype(np.float32),
             "o2": rng.normal(size=(8, 10)).astype(np.float32), "u": rng.uniform(-1, 1, (8, 4)).astype(np.float32),
             "r": -np.ones(8, np.float32), "is_demo": np.zeros(8, bool)}
    before = agent.act(o, g, explore=False, rng=rng)
    for _ in range(3):
        agent.update(batch)
    assert not np.allclose(agent.act(o, g, explore=False, rng=rng), before)
    check()
    other = oe.Agent(cfg, dims, envs.SPARSE_MIN_REWARD)
    other.load_state_dict(agent.state_dict())
    np.testing.assert_allclose(other.act(o, g, explore=False, rng=rng), torch_actor(), atol=1e-6)


def test_actor_weight_decay_shrinks_only_the_actors_weights_and_zero_keeps_the_papers_adam():
    """Beyond the paper (--actor-weight-decay wd, AdamW): each step scales the actor's parameters by
    (1 - lr * wd) besides Adam's step. With lambda1 = 0 and no demo rows the actor's gradient is 0,
    so the scaling is all that moves it."""
    dims, rng = {"o": 10, "g": 3, "u": 4, "T": 5}, np.random.default_rng(0)
    batch = {"o": rng.normal(size=(8, 10)).astype(np.float32), "g": rng.normal(size=(8, 3)).astype(np.float32),
             "o2": rng.normal(size=(8, 10)).astype(np.float32), "u": rng.uniform(-1, 1, (8, 4)).astype(np.float32),
             "r": -np.ones(8, np.float32), "is_demo": np.zeros(8, bool)}
    for wd in (0.0, 0.5):
        cfg = oe.Config(env="FetchReach", demos="none", hidden=16, layers=1, batch_size=8, lambda1=0.0,
                        actor_weight_decay=wd).resolved()
        agent = oe.Agent(cfg, dims, envs.SPARSE_MIN_REWARD)
        assert type(agent.actor_opt) is (torch.optim.AdamW if wd else torch.optim.Adam)
        assert type(agent.critic_opt) is torch.optim.Adam
        before = {k: v.clone() for k, v in agent.actor.state_dict().items()}
        agent.update(batch)
        for k, v in agent.actor.state_dict().items():
            torch.testing.assert_close(v, before[k] * (1 - cfg.lr_actor * wd))


def test_target_noise_smooths_the_target_action_within_its_clip_and_zero_keeps_the_papers_target():
    """Beyond the paper (--target-noise sigma, TD3): y = r + gamma Q'(s', clip(pi'(s') + eps, -1, 1)), eps
    ~ N(0, sigma^2) clipped to +-2.5 sigma. A target critic that returns its action's first component shows
    the action it was given: (y - r) / gamma."""
    class FirstComponent(torch.nn.Module):
        def forward(self, x, a):
            return a[:, 0]

    class Constant(torch.nn.Module):
        def forward(self, x):
            return torch.full((len(x), 4), 0.9)

    dims, n = {"o": 10, "g": 3, "u": 4, "T": 5}, 20_000
    x2, r = torch.zeros(n, 13), -torch.ones(n)          # r = -1 keeps y inside its clip range [-50, 0]
    actions = {}
    for sigma in (0.0, 0.2):
        cfg = oe.Config(env="FetchReach", demos="none", hidden=16, layers=1, target_noise=sigma).resolved()
        agent = oe.Agent(cfg, dims, envs.SPARSE_MIN_REWARD)
        agent.actor_targ, agent.critic_targ = Constant(), FirstComponent()
        torch.manual_seed(0)
        actions[sigma] = (agent.bellman_target(x2, r) - r) / cfg.gamma
        torch.manual_seed(0)
        torch.testing.assert_close((agent.bellman_target(x2, r) - r) / cfg.gamma, actions[sigma])  # seeded
    torch.testing.assert_close(actions[0.0], torch.full((n,), 0.9))
    noisy = actions[0.2]
    assert noisy.min() >= 0.9 - 2.5 * 0.2 - 1e-5 and noisy.max() <= 1.0 + 1e-5     # eps clipped, then the action
    at_bound = (noisy > 1.0 - 1e-5).float().mean().item()
    assert abs(at_bound - 0.3085) < 0.02                                           # P(eps > 0.1) = P(z > 0.5)


def test_the_achieved_goal_is_found_where_each_env_keeps_it_in_the_observation():
    for name, where in (("BitFlip", slice(0, 10)), ("FetchReach", slice(0, 3)), ("FetchPickAndPlace", slice(3, 6)),
                        ("FetchStack3", slice(3, 12))):
        env = envs.make_env(oe.Config(env=name, demos="none"))
        assert envs.achieved_goal_in_observation(env) == where
        obs, _ = env.reset(seed=1)
        for _ in range(5):                          # it stays there as the env moves
            obs, *_ = env.step(env.action_space.sample())
        np.testing.assert_array_equal(obs["observation"][where], obs["achieved_goal"])


def test_goal_relative_inputs_add_g_minus_the_achieved_goal_and_acting_computes_the_same_function():
    """Beyond the paper (--goal-relative): the networks' input is [o, g, g - ag] normalised, ag = o[ag_in_o]
    in the goal normaliser's units; without the flag it stays the paper's [o, g]."""
    dims, rng = {"o": 10, "g": 3, "u": 4, "T": 5}, np.random.default_rng(0)
    o, g = rng.normal(size=(6, 10)).astype(np.float32), rng.normal(size=(6, 3)).astype(np.float32)
    plain = oe.Agent(oe.Config(env="FetchReach", demos="none", hidden=16, layers=2).resolved(), dims,
                     envs.SPARSE_MIN_REWARD, slice(3, 6))
    assert plain.inputs(o, g).shape == (6, 13)                                  # the flag off: the slice unused
    cfg = oe.Config(env="FetchReach", demos="none", hidden=16, layers=2, goal_relative=True).resolved()
    agent = oe.Agent(cfg, dims, envs.SPARSE_MIN_REWARD, slice(3, 6))
    agent.update_normalizer({"o": rng.normal(size=(50, 10)) * 3, "g": rng.normal(size=(50, 3)) + 1.0})
    x = agent.inputs(o, g)
    assert x.shape == (6, 16) and agent.actor.net[0].in_features == agent.critic.net[0].in_features - 4 == 16
    std = torch.as_tensor(agent.g_norm.std, dtype=torch.float32)
    torch.testing.assert_close(x[:, 13:], torch.as_tensor(g - o[:, 3:6]) / std)
    with torch.no_grad():
        np.testing.assert_allclose(agent.act(o, g, explore=False, rng=rng), agent.actor(x).numpy(), atol=1e-6)
    with pytest.raises(errors.UsageError, match="achieved goal"):
        oe.Agent(cfg, dims, envs.SPARSE_MIN_REWARD)                               # nowhere to read ag from
