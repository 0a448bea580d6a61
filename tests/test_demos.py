"""Section IV of the paper: demo buffer, BC loss, Q-filter, resets to demo states, demo files."""
import copy
import json

import numpy as np
import pytest
import torch

import cli
import demo_file
import demos
import envs
import errors
import runlog
import oe
from npz_edits import rewrite

PICK = "FetchPickAndPlace-v4"


@pytest.fixture(scope="module")
def pick_file(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("demos") / "pick.npz")
    demos.save(path, *demos.record(PICK, 4, seed=7))
    return path


@pytest.fixture(scope="module")
def pick_env():
    return envs.make_env(oe.Config(env="FetchPickAndPlace", demos="none"))


def dims_of(env):
    return envs.env_dims(env)


# -- the Q-filter and the BC loss ------------------------------------------------------------

def test_q_filter_mask_is_exactly_q_demo_greater_than_q_pi_row_by_row():
    q_demo, q_pi = torch.randn(500), torch.randn(500)
    q_pi[:10] = q_demo[:10]                                  # ties are not "better"
    mask = oe.q_filter_mask(q_demo, q_pi)
    assert mask.tolist() == [bool(a > b) for a, b in zip(q_demo.tolist(), q_pi.tolist())]
    assert not mask[:10].any()


def test_bc_loss_is_the_sum_of_squared_errors_over_kept_rows_and_zero_on_agent_rows():
    pi, a = torch.randn(8, 4), torch.randn(8, 4)
    is_demo = torch.tensor([False] * 5 + [True] * 3)
    expected = ((pi[5:] - a[5:]) ** 2).sum()
    torch.testing.assert_close(oe.bc_loss(pi, a, is_demo), expected)
    a_changed = a.clone()
    a_changed[:5] += 10.0                                    # agent rows do not matter
    torch.testing.assert_close(oe.bc_loss(pi, a_changed, is_demo), expected)
    assert oe.bc_loss(pi, a, torch.zeros(8, dtype=torch.bool)) == 0.0


def mixed_batch(n=64, n_demo=16, seed=0):
    rng = np.random.default_rng(seed)
    return {"o": rng.normal(size=(n, 5)).astype(np.float32), "g": rng.normal(size=(n, 3)).astype(np.float32),
            "o2": rng.normal(size=(n, 5)).astype(np.float32), "u": rng.uniform(-1, 1, (n, 2)).astype(np.float32),
            "r": -rng.integers(0, 2, n).astype(np.float32), "is_demo": np.arange(n) >= n - n_demo}


def agent_pair(**kw):
    cfg = oe.Config(env="FetchPickAndPlace", demos="given.npz", hidden=32, layers=2, demo_rows=16,
                    batch_size=64, **kw).resolved()
    torch.manual_seed(0)
    agent = oe.Agent(cfg, {"o": 5, "g": 3, "u": 2, "T": 10}, envs.SPARSE_MIN_REWARD)
    return cfg, agent


def actor_grads(agent):
    return torch.cat([p.grad.flatten() for p in agent.actor.parameters()])


def test_turning_the_bc_loss_on_changes_the_actors_gradient_by_lambda2_grad_l_bc():
    """The OpenAI baselines bug computed L_BC and then overwrote it: here it must reach the actor."""
    cfg, agent_on = agent_pair(bc=True, qfilter=False)
    agent_off = copy.deepcopy(agent_on)
    agent_off.cfg = dataclasses_replace(cfg, bc=False)
    probe = copy.deepcopy(agent_on)
    batch = mixed_batch()
    agent_on.update(batch)
    agent_off.update(batch)
    diff = actor_grads(agent_on) - actor_grads(agent_off)
    assert diff.abs().max() > 1e-6
    # the difference is exactly lambda2 * grad L_BC, evaluated at the same parameters
    x = probe.inputs(batch["o"], batch["g"])
    l_bc = oe.bc_loss(probe.actor(x), torch.from_numpy(batch["u"]), torch.from_numpy(batch["is_demo"]))
    grad = torch.autograd.grad(cfg.lambda2 * l_bc, list(probe.actor.parameters()))
    torch.testing.assert_close(diff, torch.cat([g.flatten() for g in grad]), atol=1e-6, rtol=1e-4)


def dataclasses_replace(cfg, **kw):
    import dataclasses
    return dataclasses.replace(cfg, **kw)


def test_the_q_filter_keeps_exactly_the_demo_rows_whose_action_beats_the_actors():
    cfg, agent = agent_pair(bc=True, qfilter=True)
    batch = mixed_batch()
    probe = copy.deepcopy(agent)
    # the actor step sees the critic after the critic step: reproduce that critic
    probe_cfg = probe.cfg
    stats = agent.update(batch)
    probe.critic.load_state_dict(agent.critic.state_dict())
    d = batch["is_demo"]
    x = probe.inputs(batch["o"][d], batch["g"][d])
    with torch.no_grad():
        mask = oe.q_filter_mask(probe.critic(x, torch.from_numpy(batch["u"][d])), probe.critic(x, probe.actor(x)))
    assert stats["qfilter_accept"] == pytest.approx(mask.float().mean().item())
    assert probe_cfg.qfilter


def test_bc_never_acts_without_demo_rows():
    cfg, agent_on = agent_pair(bc=True, qfilter=False)
    agent_off = copy.deepcopy(agent_on)
    agent_off.cfg = dataclasses_replace(cfg, bc=False)
    batch = mixed_batch(n_demo=0)
    agent_on.update(batch)
    agent_off.update(batch)
    torch.testing.assert_close(actor_grads(agent_on), actor_grads(agent_off))


def test_mixed_minibatch_takes_n_d_rows_from_the_demo_buffer(pick_file, pick_env):
    dims = dims_of(pick_env)
    d = demos.load(pick_file, PICK, dims)
    demo_buf = oe.demo_buffer(d, dims)
    agent_buf = oe.EpisodeBuffer(10, dims)
    agent_buf.store({"o": d.o * 0 + 7.0, "ag": d.ag, "g": d.g, "u": d.u})     # agent rows: o == 7
    cfg = oe.Config(env="FetchPickAndPlace", demos=pick_file).resolved()
    b = oe.sample_minibatch(cfg, agent_buf, demo_buf, envs.goal_reward_fn(pick_env), np.random.default_rng(0))
    assert len(b["o"]) == cfg.batch_size == 1024 and b["is_demo"].sum() == cfg.demo_rows == 128
    assert (b["o"][~b["is_demo"]] == 7.0).all() and not (b["o"][b["is_demo"]] == 7.0).all(1).any()


# -- resets to demonstration states ------------------------------------------------------------

def test_a_reset_to_a_demo_state_reproduces_that_demos_recorded_observation(pick_file, pick_env):
    d = demos.load(pick_file, PICK, dims_of(pick_env))
    pick_env.reset(seed=0)
    for episode, t in [(0, 0), (1, 17), (3, 49), (2, 50)]:
        obs = demo_file.set_sim_state(pick_env, d.state_at(episode, t), goal=d.ag[episode, -1])
        np.testing.assert_allclose(obs["observation"], d.o[episode, t], atol=1e-5)
        np.testing.assert_allclose(obs["achieved_goal"], d.ag[episode, t], atol=1e-5)
        np.testing.assert_allclose(obs["desired_goal"], d.ag[episode, -1], atol=1e-6)


def test_reset_to_demo_state_samples_a_demo_and_uses_its_final_achieved_goal(pick_file, pick_env):
    d = demos.load(pick_file, PICK, dims_of(pick_env))
    pick_env.reset(seed=0)
    obs = oe.reset_to_demo_state(pick_env, d, np.random.default_rng(5))
    rng = np.random.default_rng(5)
    episode, t = int(rng.integers(len(d.u))), int(rng.integers(d.u.shape[1]))
    np.testing.assert_allclose(obs["observation"], d.o[episode, t], atol=1e-5)
    np.testing.assert_allclose(pick_env.unwrapped.goal, d.ag[episode, -1], atol=1e-6)


def test_evaluation_never_starts_from_a_demo_state(pick_file, pick_env):
    cfg = oe.Config(env="FetchPickAndPlace", demos=pick_file, hidden=8, layers=1).resolved()
    dims = dims_of(pick_env)
    agent = oe.Agent(cfg, dims, envs.min_reward(pick_env))
    d = demos.load(pick_file, PICK, dims)
    _, stats = oe.rollout([pick_env], agent, dims, np.random.default_rng(0), explore=True, demos=d, reset_prob=1.0)
    assert stats["from_demo"].all()
    calls = []
    original = oe.reset_to_demo_state
    oe.reset_to_demo_state = lambda *a: calls.append(a) or original(*a)
    try:
        oe.evaluate([pick_env], agent, dims, 2, np.random.default_rng(0))
    finally:
        oe.reset_to_demo_state = original
    assert calls == []


# -- the demonstrators -------------------------------------------------------------------------

def test_pick_and_place_demonstrator_succeeds_at_least_95_percent():
    _, meta = demos.record(PICK, 100, seed=123, keep_failures=True)
    assert meta["demonstrator_success_rate"] >= 0.95


def test_push_demonstrator_succeeds_at_least_90_percent():
    _, meta = demos.record("FetchPush-v4", 60, seed=123, keep_failures=True)
    assert meta["demonstrator_success_rate"] >= 0.9


def test_demo_files_keep_only_successes_and_record_how_they_were_made(pick_file):
    with np.load(pick_file, allow_pickle=False) as f:
        assert f["success"].all() and len(f["success"]) == 4
        meta = json.loads(str(f["meta"]))
        assert f["qpos"].shape[:2] == (4, 51) and f["mocap_pos"].shape[2:] == (1, 3)
    assert meta["env_id"] == PICK and meta["horizon"] == 50 and "mujoco" in meta["versions"]


def test_a_demos_steps_to_success_are_where_the_env_first_reports_success(pick_file, pick_env):
    d = demos.load(pick_file, PICK, dims_of(pick_env))
    first = demos.first_success_steps(d, envs.goal_reward_fn(pick_env))
    for e in range(len(d.u)):
        pick_env.reset()
        demo_file.set_sim_state(pick_env, d.state_at(e, 0), goal=d.g[e, 0])
        reported = [pick_env.step(u)[4]["is_success"] for u in d.u[e]]
        assert first[e] == np.argmax(reported) + 1


def test_describe_prints_a_demo_files_success_and_steps_to_success(pick_file, capsys):
    assert demos.main(["--env", "FetchPickAndPlace", "--describe", pick_file]) == 0
    assert "success 1.000 over 4 episodes, median steps to success" in capsys.readouterr().out


def test_a_policys_steps_to_success_come_from_the_envs_own_success_flag(pick_env):
    cfg = oe.Config(env="FetchPickAndPlace", demos="none", hidden=8, layers=1).resolved()
    dims = dims_of(pick_env)
    agent = oe.Agent(cfg, dims, envs.min_reward(pick_env))
    episodes = cli.play_test_episodes([pick_env], agent, dims, 3, np.random.default_rng(0))
    met = ~np.isnan(episodes["first_success"])
    assert (episodes["success"][~met] == 0).all()      # never met: cannot have succeeded at the end
    summary = runlog.summarise_episodes(np.array([1.0, 0.0, 1.0]), np.array([12.0, np.nan, 20.0]))
    assert summary == {"episodes": 3, "success": 2 / 3, "median_steps_to_success": 16.0}


# -- bad demo files: one line naming the problem --------------------------------------------------

@pytest.mark.parametrize("changes, message", [
    ({"actions": lambda a: a[:, :, :3]}, "actions has shape"),
    ({"obs": lambda o: o[:, :, :10]}, "obs has shape"),
    ({"actions": lambda a: np.where(np.arange(a.size).reshape(a.shape) == 5, np.nan, a)}, "NaN"),
    ({"desired_goal": None}, "lacks 'desired_goal'"),
    ({"meta": np.array(json.dumps({"env_id": "FetchReach-v4"}))}, "made on FetchReach-v4"),
])
def test_a_bad_demo_file_gives_a_one_line_error_naming_the_problem(pick_file, pick_env, tmp_path, changes, message):
    bad = rewrite(pick_file, tmp_path / "bad.npz", **changes)
    with pytest.raises(demo_file.DemoFileError) as e:
        demos.load(bad, PICK, dims_of(pick_env))
    assert message in str(e.value) and "\n" not in str(e.value)


def test_a_missing_or_unreadable_demo_file_is_a_usage_error(tmp_path, pick_env):
    with pytest.raises(demo_file.DemoFileError, match="no demo file"):
        demos.load(str(tmp_path / "nope.npz"), PICK, dims_of(pick_env))
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    with pytest.raises(demo_file.DemoFileError, match="cannot read"):
        demos.load(str(tmp_path / "junk.npz"), PICK, dims_of(pick_env))


def test_openai_baselines_demo_files_are_imported_but_refuse_resets(pick_file, pick_env, tmp_path):
    d = demos.load(pick_file, PICK, dims_of(pick_env))
    E, T = d.u.shape[:2]
    obs = np.empty((E, T + 1), object)
    info = np.empty((E, T), object)
    for e in range(E):
        for t in range(T + 1):
            obs[e, t] = {"observation": d.o[e, t], "achieved_goal": d.ag[e, t], "desired_goal": d.g[e, min(t, T - 1)]}
        for t in range(T):
            info[e, t] = {"is_success": np.array(1.0 if t == T - 1 else 0.0)}
    path = str(tmp_path / "baselines.npz")
    np.savez(path, obs=obs, acs=d.u, info=info)
    imported = demos.load(path, PICK, dims_of(pick_env))
    np.testing.assert_array_equal(imported.o, d.o)
    np.testing.assert_array_equal(imported.u, d.u)
    assert imported.success.all() and imported.states is None
    cfg = oe.Config(env="FetchPickAndPlace", demos=path, n_demos=E)
    with pytest.raises(errors.UsageError, match="no simulator states.*--no-resets"):
        oe.demos_for_run(cfg, dims_of(pick_env))
    cfg_no_resets = oe.Config(env="FetchPickAndPlace", demos=path, n_demos=E, resets=False)
    assert len(oe.demos_for_run(cfg_no_resets, dims_of(pick_env)).u) == E


# -- behaviour cloning alone (the paper's BC baseline) -----------------------------------------

class PoisonedReward:
    """A reward that raises if the agent ever reads it."""
    def __float__(self):
        raise AssertionError("the environment reward was read")
    __array__ = __index__ = __bool__ = __float__


class HideReward:
    def __init__(self, env):
        self.env = env

    def __getattr__(self, name):
        return getattr(self.env, name)

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        return obs, PoisonedReward(), terminated, truncated, info


def test_bc_only_never_reads_the_environment_reward_and_never_updates_a_critic(pick_file):
    cfg = oe.Config(env="FetchPickAndPlace", demos=pick_file, n_demos=4, bc_only=True, cycles=2, optim_steps=3,
                    hidden=16, layers=1, test_episodes=2, progress=False, run_dir="unused")
    run = oe.Run(cfg)
    assert not run.cfg.qfilter and not run.cfg.resets and run.cfg.strategy == "none"
    run.envs = [HideReward(e) for e in run.envs]
    run.eval_envs = [HideReward(e) for e in run.eval_envs]
    run.reward_fn = None                       # nothing may compute a reward either
    critics = {name: copy.deepcopy(getattr(run.agent, name).state_dict()) for name in ("critic", "critic_targ")}
    actor = copy.deepcopy(run.agent.actor.state_dict())
    row = run.train_epoch()
    for name, before in critics.items():
        for k, v in getattr(run.agent, name).state_dict().items():
            assert torch.equal(v, before[k]), f"{name}.{k} changed"
    assert run.agent.critic_opt.state_dict()["state"] == {}
    assert any(not torch.equal(v, actor[k]) for k, v in run.agent.actor.state_dict().items())
    assert row["bc_loss"] > 0 and np.isnan(row["critic_loss"]) and run.buffer.size == 0


# -- imperfect demonstrators -------------------------------------------------------------------

def test_an_imperfect_demonstrators_success_rate_matches_what_was_asked():
    n, asked = 100, 0.5
    arrays, meta = demos.record(PICK, n, seed=99, keep_failures=True,
                                imperfect=demos.Imperfections(success_rate=asked))
    measured = arrays["success"].mean()
    assert len(arrays["success"]) == n and meta["demonstrator_success_rate"] == measured
    assert abs(measured - asked) <= 3 * np.sqrt(asked * (1 - asked) / n)        # within sampling error
    assert meta["imperfections"]["success_rate"] == asked and meta["kept_failures"]


def test_noisy_slow_and_roundabout_demonstrations_differ_from_the_clean_ones():
    clean, _ = demos.record(PICK, 3, seed=5)
    for imperfect in (demos.Imperfections(noise=0.3), demos.Imperfections(slowdown=2.0),
                      demos.Imperfections(detour=0.1)):
        worse, meta = demos.record(PICK, 3, seed=5, keep_failures=True, imperfect=imperfect)
        assert not np.allclose(worse["actions"], clean["actions"])
        assert meta["imperfections"] == {**vars(demos.Imperfections()), **{k: v for k, v in vars(imperfect).items()}}
    slow, _ = demos.record(PICK, 3, seed=5, keep_failures=True, imperfect=demos.Imperfections(slowdown=2.0))
    assert np.abs(slow["actions"][..., :3]).max() <= 0.5 + 1e-6


def test_perturbed_recording_executes_noisy_actions_but_labels_each_state_with_the_demonstrators_own():
    clean, _ = demos.record(PICK, 2, seed=5)
    dart, meta = demos.record(PICK, 2, seed=5, perturb=0.1)
    assert meta["perturb"] == 0.1 and not np.allclose(dart["obs"], clean["obs"])      # the arm went elsewhere
    for e in range(2):
        for t in range(len(dart["actions"][e])):
            obs = {"observation": dart["obs"][e, t], "achieved_goal": dart["achieved_goal"][e, t],
                   "desired_goal": dart["desired_goal"][e, t]}
            np.testing.assert_allclose(dart["actions"][e, t], demos.pick_and_place_policy(obs), atol=1e-6)


def test_the_q_filter_margin_keeps_a_demo_action_unless_the_policy_wins_by_more_than_k_rms_bellman_errors(
        monkeypatch):
    """Beyond the paper (--qfilter-margin k): mask = Q(s, a_D) + k sigma_D > Q(s, pi(s)), sigma_D the RMS
    of Q(s, a) - y over the batch's demo rows before the critic's step; k = 0 is the paper's filter."""
    q_demo, q_pi = torch.tensor([-1.0, -1.0, -1.0]), torch.tensor([-1.1, -0.95, -0.5])
    assert oe.q_filter_mask(q_demo, q_pi).tolist() == oe.q_filter_mask(q_demo, q_pi, 0.0).tolist() == [True, False, False]
    assert oe.q_filter_mask(q_demo, q_pi, 0.1).tolist() == [True, True, False]
    seen = {}

    def recording_mask(q_demo, q_pi, margin=0.0):
        seen["margin"] = margin
        return q_demo + margin > q_pi
    monkeypatch.setattr(oe, "q_filter_mask", recording_mask)
    batch = mixed_batch()
    d = batch["is_demo"]
    for k in (0.0, 2.0):
        cfg, agent = agent_pair(bc=True, qfilter=True, qfilter_margin=k)
        probe = copy.deepcopy(agent)
        agent.update(batch)
        with torch.no_grad():
            x, x2 = probe.inputs(batch["o"][d], batch["g"][d]), probe.inputs(batch["o2"][d], batch["g"][d])
            y = probe.bellman_target(x2, torch.from_numpy(batch["r"][d]))
            rms = torch.sqrt(torch.mean(torch.square(probe.critic(x, torch.from_numpy(batch["u"][d])) - y)))
        assert float(seen["margin"]) == pytest.approx(k * rms.item(), rel=1e-5)
    assert cli.method_name(oe.Config(qfilter_margin=1.0, demos="x.npz")) == "oe-qmargin1"


# -- beyond the paper: --norm-demos-only ---------------------------------------------------------

@pytest.mark.parametrize("demos_only", [False, True])
def test_the_normaliser_sees_the_agents_episodes_unless_norm_demos_only_keeps_the_demos_statistics(
        pick_file, demos_only):
    run = oe.Run(oe.Config(env="FetchPickAndPlace", demos=pick_file, n_demos=4, optim_steps=1, num_envs=1,
                           batch_size=32, demo_rows=8, hidden=16, layers=1, norm_demos_only=demos_only,
                           progress=False, run_dir="unused"))
    norms = (run.agent.o_norm, run.agent.g_norm)
    fitted = [(n.count, n.mean.copy(), n.std.copy()) for n in norms]
    assert fitted[0][0] == 4 * run.dims["T"]                    # Run fits both to every demo transition first
    run.train_cycle([])
    for n, (count, mean, std) in zip(norms, fitted):
        if demos_only:
            assert n.count == count
            np.testing.assert_array_equal(n.mean, mean)
            np.testing.assert_array_equal(n.std, std)
        else:
            assert n.count == count + run.dims["T"]           # the cycle's one episode, every transition


# -- beyond the paper: --demo-hindsight ---------------------------------------------------------

@pytest.mark.parametrize("bc_only", [False, True])
def test_demo_hindsight_trains_on_every_demo_row_with_the_goal_its_demo_reached(pick_file, monkeypatch, bc_only):
    """The paper relabels k/(k+1) of R_D's rows as R's (a failed demo's other rows keep the goal it missed);
    --demo-hindsight gives every R_D row its demo's final achieved goal ('final'), and leaves R's rows alone.
    BC alone, whose rows otherwise keep the demos' goals, gets the same relabelled rows."""
    def train_batches(hindsight):
        run = oe.Run(oe.Config(env="FetchPickAndPlace", demos=pick_file, n_demos=4, optim_steps=2, num_envs=1,
                               batch_size=64, demo_rows=32, hidden=16, layers=1, bc_only=bc_only,
                               demo_hindsight=hindsight, progress=False, run_dir="unused"))
        seen = []
        name = "update_bc" if bc_only else "update"
        monkeypatch.setattr(run.agent, name, lambda batch: seen.append(batch) or {})
        run.train_cycle([])
        return run, seen

    def share_at(goals, finals):                          # share of the goals that are one of these final ag
        finals = {tuple(a) for a in finals}
        return np.mean([tuple(g) in finals for g in goals])

    for hindsight in (False, True):
        run, batches = train_batches(hindsight)
        demo_g = np.concatenate([b["g"][b["is_demo"]] if "is_demo" in b else b["g"] for b in batches])
        at_final = share_at(demo_g, run.demos.ag[:, -1])
        if hindsight:
            assert at_final == 1.0
        elif bc_only:
            assert at_final == 0.0                        # BC alone keeps the demos' own goals
        else:
            assert 0.6 < at_final < 1.0                   # HER's k/(k+1) = 0.8 of them
        if not bc_only:                                   # R's rows: HER's k/(k+1) either way
            agent_g = np.concatenate([b["g"][~b["is_demo"]] for b in batches])
            assert 0.6 < share_at(agent_g, run.buffer.data["ag"][:run.buffer.size, -1]) < 1.0


