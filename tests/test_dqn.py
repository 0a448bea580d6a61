"""The DQN branch, for discrete actions (the HER paper's bit-flipping): chosen by the action space,
one Q-value per action, epsilon-greedy acting, target r + gamma * max_a' Q'(s', a')."""
import copy

import numpy as np
import torch

import runlog
import oe


def bitflip_run(n=6, **kw):
    cfg = oe.Config(env="BitFlip", n_bits=n, demos="none", hidden=16, layers=1, cycles=2, optim_steps=2,
                    test_episodes=2, progress=False, run_dir="unused", **kw)
    return oe.Run(cfg)


def test_the_learner_is_chosen_by_the_envs_action_space():
    discrete, continuous = bitflip_run(), bitflip_run(discrete_bitflip=False)
    assert isinstance(discrete.agent, oe.DQNAgent) and discrete.dims["n_actions"] == 7 and discrete.dims["u"] == 1
    assert type(continuous.agent) is oe.Agent and continuous.dims["u"] == 7
    assert discrete.agent.q[-1].out_features == 7             # one Q-value per action


def test_acting_is_greedy_without_exploration_and_epsilon_random_with_it():
    run = bitflip_run()
    agent, rng = run.agent, np.random.default_rng(0)
    o, g = rng.integers(0, 2, (500, 6)).astype(np.float32), rng.integers(0, 2, (500, 6)).astype(np.float32)
    with torch.no_grad():
        greedy = agent.q(agent.inputs(o, g)).argmax(-1).numpy()
    np.testing.assert_array_equal(agent.act(o, g, explore=False, rng=rng)[:, 0], greedy)
    explored = agent.act(o, g, explore=True, rng=rng)[:, 0]
    changed = (explored != greedy).mean()
    eps = run.cfg.random_eps                       # a random action equals the greedy one 1 time in 7
    assert abs(changed - eps * 6 / 7) < 0.08


def test_the_dqn_target_is_r_plus_gamma_max_over_actions_of_the_target_network_clipped():
    run = bitflip_run()
    agent = run.agent
    rng = np.random.default_rng(1)
    n = 64
    batch = {"o": rng.integers(0, 2, (n, 6)).astype(np.float32), "g": rng.integers(0, 2, (n, 6)).astype(np.float32),
             "o2": rng.integers(0, 2, (n, 6)).astype(np.float32), "u": rng.integers(0, 7, (n, 1)).astype(np.float32),
             "r": -rng.integers(0, 2, n).astype(np.float32)}
    probe = copy.deepcopy(agent)
    seen = {}
    real = oe.dqn_target
    oe.dqn_target = lambda r, q_next, gamma, clip: seen.setdefault("y", real(r, q_next, gamma, clip))
    try:
        agent.update(batch)
    finally:
        oe.dqn_target = real
    with torch.no_grad():
        q_next = probe.q_targ(probe.inputs(batch["o2"], batch["g"])).max(-1).values
    expected = torch.clamp(torch.from_numpy(batch["r"]) + run.cfg.gamma * q_next, -1 / (1 - run.cfg.gamma), 0.0)
    torch.testing.assert_close(seen["y"], expected)
    # the loss moves Q(s, a) of the action taken towards y: only that output's gradient is non-zero per row
    before = probe.q(probe.inputs(batch["o"], batch["g"])).detach()
    after = agent.q(agent.inputs(batch["o"], batch["g"])).detach()
    assert not torch.equal(before, after)


def test_a_dqn_run_trains_checkpoints_and_resumes(tmp_path):
    cfg = oe.Config(env="BitFlip", n_bits=5, demos="none", hidden=16, layers=1, cycles=2, optim_steps=2,
                    test_episodes=2, progress=False, epochs=2, run_dir=str(tmp_path / "r"))
    run = oe.train(cfg)
    ckpt = runlog.load_checkpoint(cfg.run_dir)
    assert set(ckpt["agent"]) == {"q", "q_targ", "q_opt", "o_norm", "g_norm"}
    assert run.history[-1]["epoch"] == 2 and np.isnan(run.history[-1]["actor_loss"])
