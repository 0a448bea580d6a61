"""The command line: reproducible, resumable, and bad input is one line and a non-zero exit."""
import csv
import dataclasses
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
import torch

import cli
import runlog
import oe

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = ["--env", "BitFlip", "--no-discrete-bitflip", "--n-bits", "4", "--cycles", "2", "--optim-steps", "3",
        "--hidden", "16", "--layers", "1", "--test-episodes", "4", "--no-progress", "--her-strategy", "future"]


def run_cli(*args, cwd=ROOT):
    return subprocess.run([sys.executable, os.path.join(ROOT, "oe.py"), *args], cwd=cwd,
                          capture_output=True, text=True, timeout=300)


def rows(run_dir):
    with open(os.path.join(run_dir, "progress.csv")) as f:
        return [{k: v for k, v in r.items() if k not in runlog.TIMING_FIELDS} for r in csv.DictReader(f)]


def params(run_dir):
    ckpt = runlog.load_checkpoint(run_dir)
    return {f"{net}.{k}": v for net in ("actor", "critic", "actor_targ", "critic_targ")
            for k, v in ckpt["agent"][net].items()}


def assert_same_networks(a, b):
    pa, pb = params(a), params(b)
    assert pa.keys() == pb.keys()
    for k in pa:
        assert torch.equal(pa[k], pb[k]), k


def test_same_seed_gives_identical_logged_figures_and_networks(tmp_path):
    for name in ("a", "b"):
        cli.main(TINY + ["--epochs", "2", "--seed", "3", "--run-dir", str(tmp_path / name)])
    assert rows(tmp_path / "a") == rows(tmp_path / "b")
    assert_same_networks(tmp_path / "a", tmp_path / "b")
    cli.main(TINY + ["--epochs", "2", "--seed", "4", "--run-dir", str(tmp_path / "c")])
    assert rows(tmp_path / "a") != rows(tmp_path / "c")


def test_a_stopped_and_resumed_run_ends_exactly_like_the_run_that_never_stopped(tmp_path):
    cli.main(TINY + ["--epochs", "4", "--run-dir", str(tmp_path / "whole")])
    cli.main(TINY + ["--epochs", "2", "--run-dir", str(tmp_path / "split")])
    cli.main(["--resume", str(tmp_path / "split"), "--epochs", "4"])
    assert rows(tmp_path / "whole") == rows(tmp_path / "split")
    assert_same_networks(tmp_path / "whole", tmp_path / "split")


def test_resume_with_demos_and_resets_is_exact(tmp_path):
    import demos
    demo_file = str(tmp_path / "pick.npz")
    demos.save(demo_file, *demos.record("FetchPickAndPlace-v4", 3, seed=1))
    args = ["--env", "FetchPickAndPlace", "--demos", demo_file, "--n-demos", "3", "--cycles", "1",
            "--optim-steps", "2", "--batch-size", "32", "--demo-rows", "8", "--hidden", "16", "--layers", "1",
            "--test-episodes", "2", "--reset-prob", "0.5", "--no-progress"]
    cli.main(args + ["--epochs", "3", "--run-dir", str(tmp_path / "whole")])
    cli.main(args + ["--epochs", "1", "--run-dir", str(tmp_path / "split")])
    cli.main(["--resume", str(tmp_path / "split"), "--epochs", "3"])
    assert rows(tmp_path / "whole") == rows(tmp_path / "split")
    assert_same_networks(tmp_path / "whole", tmp_path / "split")
    assert float(rows(tmp_path / "whole")[-1]["qfilter_accept"]) >= 0.0


def test_a_run_writes_csv_png_config_and_checkpoint_and_play_evaluates_it(tmp_path):
    d = tmp_path / "run"
    cli.main(TINY + ["--epochs", "1", "--run-dir", str(d)])
    assert {"progress.csv", "success.png", "config.json", "checkpoint.pt"} <= set(os.listdir(d))
    ckpt = runlog.load_checkpoint(str(d))
    assert {"agent", "workers", "config", "epoch"} <= set(ckpt)
    assert {"buffer", "rng", "torch_rng", "env_rngs"} <= set(ckpt["workers"][0])
    assert set(ckpt["agent"]) >= {"actor_opt", "critic_opt", "o_norm", "g_norm"}
    r = run_cli("--play", str(d / "checkpoint.pt"))
    assert r.returncode == 0 and r.stdout.startswith("test success"), r.stderr
    assert "median steps to success" in r.stdout


@pytest.mark.parametrize("agent", ["ddpg", "dqn"])
def test_play_with_target_policy_acts_with_the_target_networks_weights(tmp_path, agent):
    d = tmp_path / "run"
    flags = TINY if agent == "ddpg" else [f for f in TINY if f != "--no-discrete-bitflip"]
    cli.main(flags + ["--epochs", "1", "--run-dir", str(d)])
    ckpt = runlog.load_checkpoint(str(d))
    cfg = oe.Config(**{**ckpt["config"], "demos": "none"})
    trained, target = ("actor", "actor_targ") if agent == "ddpg" else ("q", "q_targ")
    assert not all(torch.equal(v, ckpt["agent"][target][k]) for k, v in ckpt["agent"][trained].items())
    o, g = np.random.default_rng(0).standard_normal((2, 8, 4)).astype(np.float32)    # 8 states of 4 bits
    for target_policy, source in ((False, trained), (True, target)):
        run, reference = oe.Run(cfg), oe.Run(cfg)
        cli.load_agent(run, ckpt, str(d), target_policy)
        reference.agent.load_state_dict({**ckpt["agent"], trained: ckpt["agent"][source]})
        assert np.array_equal(run.agent.act(o, g, False, None), reference.agent.act(o, g, False, None)), source
    r = run_cli("--play", str(d), "--target-policy")
    assert r.returncode == 0 and r.stdout.startswith("test success"), r.stderr
    assert "its target policy" in r.stderr


def test_testing_the_target_policy_leaves_training_and_the_actors_test_as_they_were(tmp_path):
    cli.main(TINY + ["--epochs", "3", "--run-dir", str(tmp_path / "actor")])
    cli.main(TINY + ["--epochs", "3", "--run-dir", str(tmp_path / "both"), "--test-target-policy"])
    actor, both = rows(tmp_path / "actor"), rows(tmp_path / "both")
    assert all(r.pop("test_success_target") == "nan" for r in actor)
    assert all(0.0 <= float(r.pop("test_success_target")) <= 1.0 for r in both)
    assert actor == both
    assert_same_networks(tmp_path / "actor", tmp_path / "both")


def test_the_target_policy_is_tested_from_the_same_initial_states_as_the_actor():
    run = oe.Run(oe.Config(env="FetchPush", demos="none", test_target_policy=True))
    for _ in range(2):
        for actor_env, target_env in zip(run.eval_envs, run.target_test_envs):
            a, b = actor_env.reset()[0], target_env.reset()[0]
            assert all(np.array_equal(a[k], b[k]) for k in a)


def test_a_resumed_run_that_tests_the_target_policy_is_exact(tmp_path):
    flags = TINY + ["--test-target-policy"]
    cli.main(flags + ["--epochs", "4", "--run-dir", str(tmp_path / "whole")])
    cli.main(flags + ["--epochs", "2", "--run-dir", str(tmp_path / "split")])
    cli.main(["--resume", str(tmp_path / "split"), "--epochs", "4"])
    assert rows(tmp_path / "whole") == rows(tmp_path / "split")


def test_bc_alone_keeps_a_polyak_average_of_its_actor_for_its_target_policy(tmp_path):
    import demos
    demo_file, d = str(tmp_path / "pick.npz"), tmp_path / "bc"
    demos.save(demo_file, *demos.record("FetchPickAndPlace-v4", 3, seed=1))
    args = ["--env", "FetchPickAndPlace", "--bc-only", "--demos", demo_file, "--n-demos", "3", "--cycles", "2",
            "--optim-steps", "2", "--demo-rows", "8", "--hidden", "16", "--layers", "1", "--test-episodes", "2",
            "--polyak", "0.5", "--no-progress", "--test-target-policy"]
    cli.main(args + ["--epochs", "1", "--run-dir", str(d)])
    ckpt = runlog.load_checkpoint(str(d))
    initial = oe.Run(oe.Config(**ckpt["config"])).agent.actor_targ.state_dict()
    for k, v in ckpt["agent"]["actor_targ"].items():     # moved from its initial weights, trailing the actor
        assert not torch.equal(v, initial[k]) and not torch.equal(v, ckpt["agent"]["actor"][k]), k
    assert 0.0 <= float(rows(d)[0]["test_success_target"]) <= 1.0


def test_when_no_episode_succeeds_the_median_steps_to_success_is_none_not_nan():
    never = runlog.summarise_episodes(np.zeros(4), np.full(4, np.nan))
    assert runlog.success_text(never) == "success 0.000 over 4 episodes, median steps to success none"
    twice = runlog.summarise_episodes(np.array([1.0, 0.0, 1.0, 0.0]), np.array([10, np.nan, 20, np.nan]))
    assert runlog.success_text(twice) == "success 0.500 over 4 episodes, median steps to success 15.0"


def one_line_error(r, *words):
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "Traceback" not in r.stderr, r.stderr
    for w in words:
        assert w in lines[0]


def test_unknown_env_is_a_one_line_error():
    one_line_error(run_cli("--env", "FetchJuggle"), "unknown env", "FetchJuggle")


def test_zero_bits_is_a_one_line_error():
    one_line_error(run_cli("--env", "BitFlip", "--n-bits", "0"), "--n-bits")


def test_missing_checkpoint_is_a_one_line_error(tmp_path):
    one_line_error(run_cli("--play", str(tmp_path / "nope.pt")), "no checkpoint")
    one_line_error(run_cli("--resume", str(tmp_path)), "no checkpoint")


def test_checkpoint_of_another_env_is_refused_and_nothing_is_overwritten(tmp_path):
    d = tmp_path / "run"
    cli.main(TINY + ["--epochs", "1", "--run-dir", str(d)])
    before = {f: (d / f).read_bytes() for f in os.listdir(d)}
    one_line_error(run_cli("--play", str(d), "--env", "FetchReach"), "BitFlip-v0", "FetchReach-v4")
    one_line_error(run_cli("--resume", str(d), "--env", "FetchReach"), "BitFlip-v0", "FetchReach-v4")
    one_line_error(run_cli("--resume", str(d), "--gamma", "0.9"), "--gamma")
    one_line_error(run_cli(*TINY, "--epochs", "1", "--run-dir", str(d)), "already holds a run", "--resume")
    assert {f: (d / f).read_bytes() for f in os.listdir(d)} == before


def test_a_checkpoint_older_than_a_config_field_resumes_with_its_default_and_refuses_another_value(tmp_path):
    d = tmp_path / "run"
    cli.main(TINY + ["--epochs", "1", "--run-dir", str(d)])
    ckpt = torch.load(d / "checkpoint.pt", weights_only=True)
    del ckpt["config"]["gamma"]                      # as written by an oe.py before the field existed
    torch.save(ckpt, d / "checkpoint.pt")
    one_line_error(run_cli("--resume", str(d), "--gamma", "0.9"), "--gamma", "0.98")
    cli.main(["--resume", str(d), "--epochs", "2", "--gamma", "0.98"])
    assert len(rows(d)) == 2


def test_a_copied_run_resumes_in_the_copy_and_leaves_the_original_alone(tmp_path):
    original, copy = tmp_path / "original", tmp_path / "copy"
    cli.main(TINY + ["--epochs", "1", "--run-dir", str(original)])
    shutil.copytree(original, copy)
    before = {f: (original / f).read_bytes() for f in os.listdir(original)}
    cli.main(["--resume", str(copy / "checkpoint.pt"), "--epochs", "2"])
    assert {f: (original / f).read_bytes() for f in os.listdir(original)} == before
    assert len(rows(copy)) == 2


def test_a_checkpoint_of_two_workers_resumes_only_with_two(tmp_path):
    d = tmp_path / "run"
    cli.main(TINY + ["--epochs", "1", "--run-dir", str(d)])
    ckpt = runlog.load_checkpoint(str(d))
    ckpt["workers"] = ckpt["workers"] * 2            # as if written by 2 torchrun workers
    torch.save(ckpt, d / "checkpoint.pt")
    one_line_error(run_cli("--resume", str(d), "--epochs", "2"), "2 worker(s)", "--nproc_per_node=2")


def test_a_corrupt_checkpoint_is_a_one_line_error(tmp_path):
    (tmp_path / "checkpoint.pt").write_bytes(b"garbage")
    one_line_error(run_cli("--play", str(tmp_path)), "cannot read checkpoint")


@pytest.mark.parametrize("args, words", [
    (["--env", "FetchReach", "--n-bits", "5"], ["--n-bits", "BitFlip"]),
    (["--env", "BitFlip", "--no-bc"], ["--bc", "demonstrations"]),
    (["--env", "FetchPickAndPlace", "--demos", "none", "--no-qfilter"], ["--qfilter", "demonstrations"]),
    (["--env", "FetchPickAndPlace", "--no-bc", "--qfilter"], ["--qfilter", "--no-bc"]),
    (["--reset-prob", "1.5"], ["--reset-prob"]),
    (["--no-resets", "--reset-prob", "0.5"], ["--reset-prob", "--no-resets"]),
    (["--bc-only", "--qfilter"], ["--bc-only", "--qfilter"]),
    (["--env", "FetchReach", "--reward", "step"], ["--reward", "FetchStack"]),
    (["--her-strategy", "past"], ["--her-strategy"]),
    (["--no-qfilter", "--qfilter-margin", "1"], ["--qfilter-margin", "--qfilter"]),
    (["--qfilter-margin", "-0.5"], ["--qfilter-margin", "at least 0"]),
    (["--env", "FetchReach", "--no-discrete-bitflip"], ["--discrete-bitflip", "BitFlip"]),
    (["--env", "BitFlip", "--demos", "some.npz"], ["DQN", "--no-discrete-bitflip"]),
    (["--demos", "/nonexistent.npz", "--epochs", "1"], ["no demo file"]),
    (["--target-policy", "--epochs", "1"], ["--target-policy", "--play"]),
    (["--actor-weight-decay", "-0.1"], ["--actor-weight-decay", "at least 0"]),
    (["--env", "BitFlip", "--actor-weight-decay", "0.1"], ["--actor-weight-decay", "DQN"]),
    (["--env", "BitFlip", "--lr-actor", "1e-4"], ["--lr-actor", "DQN"]),
    (["--target-noise", "-0.2"], ["--target-noise", "at least 0"]),
    (["--bc-only", "--target-noise", "0.2"], ["--target-noise", "--bc-only"]),
    (["--env", "BitFlip", "--target-noise", "0.2"], ["--target-noise", "DQN"]),
    (["--env", "FetchPush", "--demos", "none", "--norm-demos-only"], ["--norm-demos-only", "demonstrations"]),
    (["--bc-half-life", "500000"], ["--bc-half-life was retired after commit 44cd22b", "stack2_confirm"]),
    (["--bc-mean-kept"], ["--bc-mean-kept was retired", "stack_search"]),
    (["--no-bc-mean-kept"], ["--bc-mean-kept was retired"]),
    (["--self-imitation=1000"], ["--self-imitation was retired", "stack3"]),
    (["--env", "FetchPush", "--bc-only", "--norm-demos-only"], ["--norm-demos-only", "BC alone"]),
    (["--env", "FetchPush", "--demos", "none", "--demo-hindsight"], ["--demo-hindsight", "demonstrations"]),
    (["--env", "FetchPush", "--bc-only", "--her-strategy", "future"], ["--bc-only", "--her-strategy"]),
])
def test_impossible_flags_and_bad_values_are_one_line_errors(args, words, tmp_path):
    one_line_error(run_cli(*args, "--run-dir", str(tmp_path / "r")), *words)


def test_runs_that_differ_in_one_setting_beyond_the_paper_get_different_default_run_dirs():
    """The default run dir (runs/<env>-<method>-s<seed>) names every flag beyond the paper and the actor's learning
    rate where it is not the paper's, so a second run
    with one of them changed does not land in the first's directory (where it would be refused)."""
    base = {"env": "FetchStack2", "demos": "x.npz", "qfilter_margin": 1.0}
    changes = [{}, {"lr_actor": 3e-4}, {"actor_weight_decay": 0.1}, {"target_noise": 0.2},
               {"goal_relative": True}, {"norm_demos_only": True},
               {"demo_hindsight": True}]
    dirs = [cli.config_from_args(dict(base, **c)).run_dir for c in changes]
    assert len(set(dirs)) == len(dirs)
    assert dirs[0] == os.path.join("runs", "FetchStack2-oe-qmargin1-demos-x-s0")
    bc = cli.config_from_args({"env": "FetchStack2", "bc_only": True, "goal_relative": True})
    assert bc.run_dir == os.path.join("runs", "FetchStack2-bc-goalrel-s0")
    hindsight = cli.config_from_args({"env": "FetchStack2", "bc_only": True, "demo_hindsight": True,
                                      "her_strategy": "future"})     # its relabelling strategy: allowed with it
    assert hindsight.run_dir == os.path.join("runs", "FetchStack2-bc-demohindsight-her-strategy-future-s0")


@pytest.mark.parametrize("flags, name", [
    (["--reset-prob", "0.5"], "FetchPickAndPlace-oe-reset-prob0.5-s0"),
    (["--precision", "bf16"], "FetchPickAndPlace-oe-precision-bf16-s0"),
    (["--test-target-policy"], "FetchPickAndPlace-oe-test-target-policy-s0"),
    (["--demos", "my.npz", "--n-demos", "50"], "FetchPickAndPlace-oe-demos-my-n-demos50-s0"),
    (["--demos", "minari:oe/pick-v0"], "FetchPickAndPlace-oe-demos-minari-oe-pick-v0-s0"),
    (["--epochs", "3", "--no-progress", "--seed", "2"], "FetchPickAndPlace-oe-s2"),
])
def test_the_default_run_dir_names_every_setting_that_differs_from_its_default(flags, name):
    """So that the README's commands, each one flag from the quick start's, never land in its directory."""
    args = cli.build_parser().parse_args(flags)
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(cli.Config) if hasattr(args, f.name)}
    assert cli.config_from_args(given).run_dir == os.path.join("runs", name)


def test_a_full_1m_transition_fetch_buffer_checkpoints_in_about_136_mib(tmp_path):
    """The checkpoint carries the replay buffer: o, ag (T+1 per episode) and g, u (T), as float32."""
    dims = {"o": 25, "g": 3, "u": 4, "T": 50}
    buf = oe.EpisodeBuffer(1_000_000 // dims["T"], dims)
    buf.size = buf.max_episodes
    path = tmp_path / "buffer.pt"
    torch.save(buf.state_dict(), path)
    mib = os.path.getsize(path) / 2 ** 20
    expected = 4 * buf.max_episodes * (51 * (25 + 3) + 50 * (3 + 4)) / 2 ** 20
    assert mib == pytest.approx(expected, rel=0.01) and 130 < mib < 140


# -- training faults: a diverged run, a failed checkpoint write, a checkpoint of another format ---

def test_a_loss_that_turns_nan_stops_the_run_naming_epoch_and_quantity_and_keeps_the_last_good_checkpoint(
        tmp_path, monkeypatch, capsys):
    d = str(tmp_path / "run")
    cli.main(TINY + ["--epochs", "1", "--run-dir", d])
    before = open(os.path.join(d, runlog.CHECKPOINT), "rb").read()
    real_update = oe.Agent.update

    def diverging(self, batch, **kw):
        stats = real_update(self, batch, **kw)
        return {**stats, "critic_loss": float("nan")}
    monkeypatch.setattr(oe.Agent, "update", diverging)
    assert cli.cli(argv=["--resume", d, "--epochs", "3"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: epoch 2: critic_loss is nan") and err.count("\n") == 1
    assert open(os.path.join(d, runlog.CHECKPOINT), "rb").read() == before
    assert runlog.load_checkpoint(d)["epoch"] == 1


def test_a_parameter_that_turns_inf_stops_the_run_naming_it(tmp_path, monkeypatch, capsys):
    real_update = oe.Agent.update

    def poisoning(self, batch, **kw):
        stats = real_update(self, batch, **kw)
        with torch.no_grad():
            self.actor.net[0].weight[0, 0] = float("inf")
        return {k: 0.0 for k in stats}           # losses that look fine: the parameter itself is checked
    monkeypatch.setattr(oe.Agent, "update", poisoning)
    assert cli.cli(argv=TINY + ["--epochs", "2", "--run-dir", str(tmp_path / "run")]) == 1
    err = capsys.readouterr().err
    assert "epoch 1: parameter actor.net.0.weight is not finite" in err and err.count("\n") == 1
    assert not os.path.exists(tmp_path / "run" / runlog.CHECKPOINT)


def test_a_failed_checkpoint_write_leaves_the_previous_checkpoint_loadable(tmp_path, monkeypatch, capsys):
    d = str(tmp_path / "run")
    cli.main(TINY + ["--epochs", "1", "--run-dir", d])
    real_save = torch.save

    def disk_full(obj, f, *a, **kw):
        with open(f, "wb") as out:
            out.write(b"half a checkpoint")
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(torch, "save", disk_full)
    assert cli.cli(argv=["--resume", d, "--epochs", "2"]) == 1
    assert "No space left on device" in capsys.readouterr().err
    monkeypatch.setattr(torch, "save", real_save)
    assert runlog.load_checkpoint(d)["epoch"] == 1
    assert not [f for f in os.listdir(d) if ".tmp" in f]                # no half-written file left


def test_a_checkpoint_carries_its_format_and_an_unknown_format_is_refused_in_one_line(tmp_path):
    d = str(tmp_path / "run")
    cli.main(TINY + ["--epochs", "1", "--run-dir", d])
    ckpt = runlog.load_checkpoint(d)
    assert ckpt["format"] == runlog.CHECKPOINT_FORMAT
    torch.save({**ckpt, "format": 99}, os.path.join(d, runlog.CHECKPOINT))
    out = run_cli("--play", d)
    assert out.returncode == 2 and "has format 99; this oe.py reads format 1" in out.stderr
    assert out.stderr.count("\n") == 1


def test_tensorboard_event_files_hold_the_same_per_epoch_figures_as_the_csv(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator
    d = str(tmp_path / "run")
    cli.main(TINY + ["--epochs", "2", "--run-dir", d])
    cli.main(["--resume", d, "--epochs", "3"])               # a resumed run appends, never repeats an epoch
    events = EventAccumulator(d)
    events.Reload()
    with open(os.path.join(d, "progress.csv")) as f:
        csv_rows = list(csv.DictReader(f))
    for key in ("test_success", "critic_loss", "actor_loss", "q_pi", "train_success", "env_steps_per_s"):
        logged = [(e.step, e.value) for e in events.Scalars(key)]
        assert [s for s, _ in logged] == [int(r["env_steps"]) for r in csv_rows], key
        np.testing.assert_allclose([v for _, v in logged], [float(r[key]) for r in csv_rows], rtol=1e-6)
    assert "bc_loss" not in events.Tags()["scalars"]          # not logged by this run (no demos): not written


def test_a_redirected_log_has_one_line_per_epoch_with_the_runs_time_left_and_no_progress_bar(tmp_path):
    out = run_cli(*[a for a in TINY if a != "--no-progress"], "--epochs", "3", "--run-dir", str(tmp_path / "r"))
    assert out.returncode == 0, out.stderr
    assert "\r" not in out.stdout + out.stderr
    epochs = [line for line in out.stdout.splitlines() if line.startswith("epoch")]
    assert len(epochs) == 3
    assert all(" left" in line for line in epochs[:2]) and " left" not in epochs[2]


def test_resuming_a_finished_run_says_so_and_how_to_extend_it(tmp_path):
    run_dir = str(tmp_path / "r")
    assert run_cli(*TINY, "--epochs", "1", "--run-dir", run_dir).returncode == 0
    out = run_cli("--resume", run_dir)
    assert out.returncode == 0
    assert out.stdout.strip() == (f"{run_dir} is trained to epoch 1 of 1: nothing to do; to train it further, "
                                  f"give the epochs it should reach: --resume {run_dir} --epochs 11")
    assert rows(run_dir)[-1]["epoch"] == "1"


def test_a_checkpoint_of_a_retired_setting_plays_at_its_off_value_and_is_refused_with_its_commit_otherwise(tmp_path):
    run_dir = str(tmp_path / "r")
    assert run_cli(*TINY, "--epochs", "1", "--run-dir", run_dir).returncode == 0
    ckpt = runlog.load_checkpoint(run_dir)
    for value, ok in ((0, True), (500000, False)):
        path = str(tmp_path / f"old{value}.pt")
        torch.save({**ckpt, "config": {**ckpt["config"], "bc_half_life": value}}, path)
        out = run_cli("--play", path)
        assert (out.returncode == 0) == ok, out.stderr
        if not ok:
            assert "--bc-half-life was retired after commit 44cd22b" in out.stderr and out.stderr.count("\n") == 1
