"""diagnose.py: it measures the critic's training loss itself, profiles the Q-filter along the demos, and
asks whether the critic values the states of successful episodes above those of failing ones."""
import copy
import dataclasses
import importlib.util
import os

import numpy as np
import pytest
import torch

import cli
import demo_file
import demos
import diagnose
import envs
import runlog
import oe

TINY = ["--env", "FetchPickAndPlace", "--cycles", "1", "--optim-steps", "2", "--batch-size", "32", "--hidden",
        "16", "--layers", "1", "--test-episodes", "2", "--epochs", "1", "--no-progress"]


def results_script(folder: str, name: str):
    """results/FOLDER/NAME.py imported as a module (the results scripts are not a package)."""
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "results", folder, f"{name}.py")
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    root = tmp_path_factory.mktemp("diagnose")
    demo_file = str(root / "pick.npz")
    demos.save(demo_file, *demos.record("FetchPickAndPlace-v4", 3, seed=5))
    made = {}
    with_demos = ["--demos", demo_file, "--n-demos", "3", "--demo-rows", "8"]
    for name, flags in (("oe", with_demos), ("her", ["--demos", "none"]), ("bc", with_demos + ["--bc-only"])):
        made[name] = str(root / name)
        cli.main(TINY + flags + ["--run-dir", made[name]])
    return made


def test_table_1_is_the_critic_loss_that_training_minimises(runs):
    run = diagnose.restore(runs["oe"])
    errors = diagnose.bellman_errors(run, 1, np.random.default_rng(11))
    assert [len(e) for e in errors.values()] == [32 - 8, 8]          # N - N_D agent rows, N_D demo rows
    batch = oe.sample_minibatch(run.cfg, run.buffer, run.demo_buf, run.reward_fn, np.random.default_rng(11))
    trained = copy.deepcopy(run.agent).update(batch)["critic_loss"]  # L_Q before the step
    assert np.concatenate([e[:, 0] for e in errors.values()]).mean() == pytest.approx(trained, rel=1e-5)


def test_table_2_covers_every_demo_step_once_with_fractions_and_nonnegative_errors(runs):
    run = diagnose.restore(runs["oe"])
    bins = diagnose.qfilter_along_demos(run, 4)
    T = run.demos.u.shape[1]
    steps = [b["steps"] for b in bins]
    assert steps[0][0] == 0 and steps[-1][1] == T - 1 and len(steps) == 4
    assert all(nxt[0] == prev[1] + 1 for prev, nxt in zip(steps, steps[1:]))     # no step twice, none left out
    assert max(hi - lo for lo, hi in steps) - min(hi - lo for lo, hi in steps) <= 1
    assert all(0.0 <= b["kept"] <= 1.0 and b["bc_error"] >= 0.0 for b in bins)
    assert all(0.0 <= b["by_slope"] <= 1.0 and -1.0 <= b["cosine"] <= 1.0 for b in bins)


def test_table_2s_slope_term_is_the_margins_first_order_term():
    """On a critic linear in the action, Q(s, a_D) - Q(s, pi) is its first-order term exactly: the
    verdict is the slope's on every row, and the cosine is that of the slope with pi - a_D."""
    class Linear(torch.nn.Module):
        def forward(self, x, a):
            return a @ torch.tensor([1.0, -2.0, 0.5, 0.0])
    class Shifted(torch.nn.Module):
        def forward(self, x):
            return torch.full((len(x), 4), 0.1)
    class Demos:
        E, T = 3, 5
        o, g = np.zeros((E, T + 1, 2), np.float32), np.zeros((E, T, 1), np.float32)
        u = np.zeros((E, T, 4), np.float32)
    class Agent:
        critic, actor = Linear(), Shifted()
        def inputs(self, o, g):
            return torch.zeros(len(o), 3)
    class Run:
        demos, agent = Demos(), Agent()
    bins = diagnose.qfilter_along_demos(Run(), 1)
    slope, step = np.array([1.0, -2.0, 0.5, 0.0]), np.full(4, 0.1)
    assert bins[0]["by_slope"] == 1.0
    assert bins[0]["margin"] == pytest.approx(-slope @ step)
    assert bins[0]["cosine"] == pytest.approx(slope @ step / np.linalg.norm(slope) / np.linalg.norm(step), rel=1e-5)


def test_her_alone_gets_the_bellman_and_ranking_tables_only_and_bc_alone_is_refused(runs, capsys):
    assert diagnose.main([runs["her"], "--batches", "2"]) == 0
    out = capsys.readouterr().out
    assert "agent rows (R)" in out and "demo rows" not in out and "Q-filter keeps" not in out
    assert "goal not met" in out and "demonstrations" not in out
    assert cli.cli(diagnose.main, [runs["bc"]]) == 2
    assert "BC-alone run: it has no critic" in capsys.readouterr().err
    assert cli.cli(diagnose.main, [os.path.join(runs["oe"], "missing")]) == 2


def test_table_3_gives_the_rl_and_bc_gradients_weighted_as_the_update_weights_them(runs):
    import dataclasses
    run = diagnose.restore(runs["oe"])
    g = diagnose.actor_gradients(run, 2, np.random.default_rng(3))
    assert (g["rl"] > 0).all() and (g["bc"] >= 0).all() and (np.abs(g["cos"]) <= 1 + 1e-6).all()
    run.cfg = dataclasses.replace(run.cfg, lambda1=2 * run.cfg.lambda1)      # twice lambda1: twice the RL norm only
    doubled = diagnose.actor_gradients(run, 2, np.random.default_rng(3))
    np.testing.assert_allclose(doubled["rl"], 2 * g["rl"], rtol=1e-5)
    np.testing.assert_allclose(doubled["bc"], g["bc"], rtol=1e-6)


def test_table_4_values_each_episode_on_its_own_goal_beside_the_return_it_collected(runs):
    run = diagnose.restore(runs["oe"])
    data, episodes = run.buffer.data, np.arange(run.buffer.size)
    ep = diagnose.episode_values(run, data, episodes)
    T = data["u"].shape[1]
    r = run.reward_fn(data["ag"][episodes, 1:], data["g"][episodes]).reshape(len(episodes), T)
    np.testing.assert_allclose(ep["to_go"][:, -1], r[:, -1])
    np.testing.assert_allclose(ep["to_go"][:, :-1], r[:, :-1] + run.cfg.gamma * ep["to_go"][:, 1:])
    assert (ep["success"] == (r[:, -1] == 0)).all()
    x = run.agent.inputs(data["o"][0, 3:4], data["g"][0, 3:4])
    with torch.no_grad():
        assert ep["v"][0, 3] == pytest.approx(run.agent.critic(x, run.agent.actor(x)).item(), rel=1e-5)
    groups = diagnose.critic_ranking(run)
    assert len(groups["demonstrations"]["v"]) == 3
    assert sum(len(groups[k]["v"]) for k in groups if k.startswith("agent")) == run.buffer.size


def test_the_auc_is_the_chance_that_the_first_group_is_valued_higher_at_the_same_step():
    low, high = np.zeros((4, 3)), np.ones((5, 3))
    assert diagnose.auc_by_step(high, low) == 1.0 and diagnose.auc_by_step(low, high) == 0.0
    rng = np.random.default_rng(0)
    same = rng.normal(size=(2000, 2))
    assert diagnose.auc_by_step(same[:1000], same[1000:]) == pytest.approx(0.5, abs=0.03)
    steps_differ = np.array([[0.0, 5.0]]), np.array([[1.0, 1.0]])   # above at step 1 only, not across steps
    assert diagnose.auc_by_step(*steps_differ) == 0.5
    assert np.isnan(diagnose.auc_by_step(np.zeros((0, 3)), low))


def test_the_critic_ascent_trains_the_actor_alone_at_the_scaled_rl_weight(runs):
    """results/stack_search/critic_ascent.py: the actor moves, the critic and the target networks stay as
    saved, and the RL term's weight is m lambda1 (m = 0: cloning alone)."""
    ascent = results_script("stack_search", "critic_ascent")
    saved = diagnose.restore(runs["oe"]).agent
    moved = ascent.ascend(runs["oe"], 10.0, 3, seed=0)
    assert moved.cfg.lambda1 == pytest.approx(10 * saved.cfg.lambda1)
    same = lambda a, b: all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters()))  # noqa: E731
    assert same(moved.critic, saved.critic) and same(moved.critic_targ, saved.critic_targ)
    assert same(moved.actor_targ, saved.actor_targ) and not same(moved.actor, saved.actor)
    assert 0.0 <= ascent.play(runs["oe"], moved, 2)["success"] <= 1.0


def test_the_noise_play_at_std_0_is_the_play_and_with_noise_acts_with_it(runs, monkeypatch):
    """results/stack3/noise_play.py: std 0 plays exactly `oe.py --play CKPT --seed 999`'s episodes; a std
    above 0 explores with that Gaussian noise and no random actions."""
    noise_play = results_script("stack3", "noise_play")
    ckpt = cli.checkpoint_for(runs["oe"], {})
    played = cli.play(runs["oe"], {"test_episodes": 4, "seed": noise_play.TEST_SEED})["success"]
    assert noise_play.success_at_noise(runs["oe"], ckpt, 0.0, 4, False) == played
    acted = []
    original = oe.Agent.act
    monkeypatch.setattr(oe.Agent, "act", lambda self, o, g, explore, rng: acted.append(
        (explore, self.cfg.random_eps, self.cfg.noise_eps)) or original(self, o, g, explore, rng))
    noise_play.success_at_noise(runs["oe"], ckpt, 0.03, 2, False)
    assert set(acted) == {(True, 0.0, 0.03)}



def test_the_held_out_imitation_error_is_l_bc_per_row_on_the_demos_past_the_trained_ones(runs, tmp_path):
    """results/stack_search/heldout_bc.py: the squared action error of the policy at each demo step, L_BC of
    that row as the training loss computes it, on the file's demos past --skip; a file with nothing past them,
    or a checkpoint of another env than the first's, is a one-line error; critic_ascent.py --heldout reports it for the actor it trained on."""
    heldout, ascent = results_script("stack_search", "heldout_bc"), results_script("stack_search", "critic_ascent")
    five = str(tmp_path / "five.npz")
    demos.save(five, *demos.record("FetchPickAndPlace-v4", 5, seed=5))
    run = diagnose.restore(runs["oe"])
    agent, T = run.agent, run.dims["T"]
    d = heldout.heldout_demos(five, envs.env_id("FetchPickAndPlace"), run.dims, 3)
    o, g, u = d.o[:, :-1].reshape(2 * T, -1), d.g.reshape(2 * T, -1), d.u.reshape(2 * T, -1)
    with torch.no_grad():
        l_bc = oe.bc_loss(agent.actor(agent.inputs(o, g)), torch.as_tensor(u), torch.ones(2 * T, dtype=torch.bool))
    assert heldout.action_errors(agent, d).sum() * 2 == pytest.approx(l_bc.item(), rel=1e-4)   # (T,): mean of 2
    assert cli.cli(heldout.main, [runs["oe"], "--heldout", five, "--skip", "5"]) == 2
    assert heldout.main([runs["oe"], "--heldout", five, "--skip", "3"]) == 0
    other_env = runlog.load_checkpoint(runs["oe"])
    other_env["env_id"] = "FetchPush-v4"                  # the held-out demos are the first checkpoint's env's
    torch.save(other_env, tmp_path / "push.pt")
    assert cli.cli(heldout.main, [runs["oe"], str(tmp_path / "push.pt"), "--heldout", five, "--skip", "3"]) == 2
    assert ascent.main([runs["oe"], "--steps", "1", "--rl-scales", "0", "--test-episodes", "0", "--heldout", five,
                        "--skip", "3"]) == 0


def test_the_held_out_error_remakes_a_runs_cached_scripted_demos_where_the_checkout_has_none(runs, tmp_path,
                                                                                           monkeypatch):
    """A checkpoint of a `--demos auto` run names the cached scripted demos (demos/, not in git): heldout_bc.py on
    a fresh checkout records them again from the demonstrator's seed, as `python oe.py` does, instead of failing."""
    heldout = results_script("stack_search", "heldout_bc")
    five = str(tmp_path / "five.npz")
    demos.save(five, *demos.record("FetchPickAndPlace-v4", 5, seed=5))
    auto = runlog.load_checkpoint(runs["oe"])
    auto["config"].update(demos="auto", n_demos=3)
    torch.save(auto, tmp_path / "auto.pt")
    monkeypatch.chdir(tmp_path)                           # no demos/ cache here
    assert heldout.main([str(tmp_path / "auto.pt"), "--heldout", five, "--skip", "3"]) == 0
    assert os.path.isfile(demo_file.cache_path("FetchPickAndPlace-v4", 3))


def test_table_2b_splits_the_filters_verdicts_by_whether_each_demo_reaches_its_goal(runs):
    run = diagnose.restore(runs["oe"])
    run.demos.success[:] = [True, False, True]                  # as an imperfect demonstrator's file would say
    groups = diagnose.qfilter_by_outcome(run, sigma_demo=0.5)
    assert [g["episodes"] for g in groups.values()] == [2, 1]   # no give-up rows: the failed demo never stops
    T = run.demos.u.shape[1]
    assert [g["rows"] for g in groups.values()] == [2 * T, T]
    overall = np.mean([b["kept"] for b in diagnose.qfilter_along_demos(run, T)])    # table 2, one bin per step
    kept = sum(g["paper"] * g["rows"] for g in groups.values()) / (3 * T)
    assert kept == pytest.approx(overall)                       # the paper's filter, as table 2 has it
    assert all(g["own"] == g["paper"] for g in groups.values())  # the paper's form: no margin
    run.cfg = dataclasses.replace(run.cfg, qfilter_margin=1e6)   # a margin no value gap can pass
    assert all(g["own"] == 1.0 for g in diagnose.qfilter_by_outcome(run, 0.5).values())
    run.cfg = dataclasses.replace(run.cfg, qfilter=False)
    assert all(g["own"] == 1.0 for g in diagnose.qfilter_by_outcome(run, 0.5).values())
    assert "this run's filter keeps (margin none: --no-qfilter)" in diagnose.outcome_table(groups, run, 0.5)


def test_table_2b_takes_a_failed_demos_trailing_still_open_actions_as_its_give_up_rows(runs):
    """The rows claim 3's filter exists to drop: where a demonstrator that fails has given up (demos.GIVE_UP to the
    end of the episode), apart from the same demo's rows before, and from a successful demo that stands still."""
    run = diagnose.restore(runs["oe"])
    run.demos.success[:] = [True, False, True]
    T = run.demos.u.shape[1]
    run.demos.u[:, -4:] = demos.GIVE_UP                           # every demo still and open for its last 4 steps
    run.demos.u[1, -6] = demos.GIVE_UP                            # ... and once before, not part of the trailing run
    assert diagnose.give_up_rows(run.demos.u, run.demos.success).sum(axis=1).tolist() == [0, 4, 0]
    groups = diagnose.qfilter_by_outcome(run, sigma_demo=0.5)
    assert [(g["episodes"], g["rows"]) for g in groups.values()] == [(2, 2 * T), (1, T - 4), (1, 4)]
    assert "their give-up rows" in diagnose.outcome_table(groups, run, 0.5)


def test_the_margin_sweep_keeps_what_the_paper_filter_keeps_at_0_and_every_row_at_a_wide_margin(runs):
    """results/stack2_giveups/margins.py: at m = 0 the share of rows kept is table 2b's paper's filter, per group;
    a margin wider than any value gap keeps them all; a group with no rows is left out."""
    margins = results_script("stack2_giveups", "margins")
    run = diagnose.restore(runs["oe"])
    run.demos.success[:] = [True, False, True]
    run.demos.u[1, -4:] = demos.GIVE_UP
    groups = margins.margins_by_group(run)
    assert [len(g["margin"]) for g in groups.values()] == [2 * run.dims["T"], 4]
    paper = diagnose.qfilter_by_outcome(run, sigma_demo=0.5)
    assert np.mean(groups["successful demos"]["margin"] > 0) == pytest.approx(paper["reach their goal"]["paper"])
    run.demos.g[:] = run.demos.ag[:, -1:]                          # every demo's goal its final achieved goal
    assert np.allclose(margins.margins_by_group(run, relabelled=True)["give-up rows"]["q_demo"],
                       margins.margins_by_group(run)["give-up rows"]["q_demo"])
    lines = margins.table({"ckpt": groups}, [0.0, 1e6]).splitlines()[2:]
    assert [line.rsplit("|", 2)[-2].strip() for line in lines] == ["1.00", "1.00"]
    run.demos.success[:] = True
    assert list(margins.margins_by_group(run)) == ["successful demos"]


def test_the_endings_sort_failures_into_give_ups_still_closed_and_moving_and_the_play_is_oe_plays(runs, tmp_path):
    """results/stack2_giveups/give_ups.py: a failure whose gripper stays within STILL_DISTANCE over the last
    STILL_STEPS steps with its gripper action open is a give-up; a checkpoint's episodes are `oe.py --play`'s."""
    give_ups = results_script("stack2_giveups", "give_ups")
    T, L = 30, give_ups.STILL_STEPS
    grip = np.zeros((4, T + 1, 3))
    grip[:, :T - L] = np.linspace(0, 1, T - L)[:, None]             # every episode moves at first ...
    grip[:, T - L:] = 1.0
    grip[3, T - L:, 0] = np.linspace(1, 2, L + 1)                   # ... episode 3 goes on moving
    actions = np.zeros((4, T, 4))
    actions[[0, 1], :, 3] = demos.OPEN                              # 0, 1 open; 2 closed
    shares = give_ups.endings(grip, actions, np.array([1.0, 0.0, 0.0, 0.0]))
    assert [shares[k] for k in ("success", "fail, still, open", "fail, still, closed", "fail, moving")] \
        == [0.25, 0.25, 0.25, 0.25]
    played = cli.play(runs["oe"], {"test_episodes": 2, "seed": give_ups.TEST_SEED})["success"]
    assert give_ups.play_endings(runs["oe"], 2, target_policy=False)["success"] == played
    assert cli.cli(give_ups.main, ["--demos", str(tmp_path / "none.npz")]) == 2


def test_the_successes_file_keeps_a_demo_files_successful_episodes_and_overwrites_nothing(tmp_path):
    """results/stack2_giveups/successes.py: the successful episodes of a demo file, loadable as demos, the
    source's meta kept; an existing output, a file that is no demo file or has no success is one line."""
    successes = results_script("stack2_giveups", "successes")
    source, out = str(tmp_path / "some.npz"), str(tmp_path / "ok.npz")
    demos.save(source, *demos.record("FetchPickAndPlace-v4", 4, seed=5, keep_failures=True,
                                     imperfect=demos.Imperfections(success_rate=0.5)))
    with np.load(source) as d:
        wins = int(d["success"].sum())
        kept_rows = d["actions"][d["success"].astype(bool)]
    assert 0 < wins < 4, "the seed gives a mix of successes and failures"
    assert successes.main([source, out]) == 0
    run = oe.Run(oe.Config(env="FetchPickAndPlace", demos="none"))
    loaded = demo_file.load(out, envs.env_id("FetchPickAndPlace"), run.dims)
    assert loaded.success.all() and len(loaded.u) == wins and np.array_equal(loaded.u, kept_rows)
    assert loaded.meta["seed"] == 5 and "successful episodes" in loaded.meta["subset_of"]
    before = os.path.getmtime(out)
    assert cli.cli(successes.main, [source, out]) == 2 and os.path.getmtime(out) == before
    (tmp_path / "junk.npz").write_text("not a zip")
    assert cli.cli(successes.main, [str(tmp_path / "junk.npz"), str(tmp_path / "x.npz")]) == 2


def test_the_campaign_index_gives_each_runs_own_flags_how_far_it_got_and_whether_it_finished(tmp_path, monkeypatch):
    arms = results_script("stack_search", "arms")
    runs = {"oe/seed0": ("", "wall:    812 s"),
            "no-qfilter/seed0": (" --no-qfilter", "wall:    IN FLIGHT since 2026-12-21T01:30:29Z, 60 s so far"),
            "no-qfilter/seed1": (" --no-qfilter", "wall:    IN FLIGHT when lost (since 2026-12-18T19:18:58Z, 10 s)")}
    for path, (flags, wall) in runs.items():
        (tmp_path / "group" / path).parent.mkdir(parents=True, exist_ok=True)
        seed = path[-1]
        (tmp_path / "group" / f"{path}.txt").write_text(
            f"command: python oe.py --env FetchStack2 --demos /root/x/demos/d.npz{flags} --seed {seed} --no-progress\n"
            f"commit:  abc1234\n{wall}\n")
        (tmp_path / "group" / f"{path}.csv").write_text(
            "epoch,env_steps,test_success,test_success_target\n"
            + "".join(f"{i},{1000 * i},{0.1 * i:.1f},\n" for i in range(1, 7)))
    monkeypatch.setattr(arms, "RESULTS", str(tmp_path))
    monkeypatch.setattr(arms, "FOLDERS", {"group": "a test"})
    table = arms.folder_table("group")
    assert "every run `--env FetchStack2 --demos demos/d.npz` plus its flags" in table
    assert "| `oe` | `-` | 0 | 6,000 | 0.40 / - | 0.40 (6k) | - | abc1234 |  |" in table
    assert "| `no-qfilter` | `--no-qfilter` | 0 | 6,000 |" in table and table.count("| in flight |") == 1
    assert table.count("| lost |") == 1
