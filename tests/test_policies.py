"""Policy files: a checkpoint's acting networks, normalisers and config alone, written by --export-policy.
They play exactly as the checkpoint they came from, and can be neither resumed nor diagnosed."""
import os
import subprocess
import sys

import pytest
import torch

import cli
import runlog

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = ["--env", "BitFlip", "--no-discrete-bitflip", "--n-bits", "4", "--cycles", "2", "--optim-steps", "3",
        "--hidden", "16", "--layers", "1", "--test-episodes", "4", "--no-progress", "--epochs", "2"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    run_dir = str(tmp_path_factory.mktemp("runs") / "run")
    assert cli.main(TINY + ["--run-dir", run_dir]) == 0
    policy = os.path.join(os.path.dirname(run_dir), "policy.pt")
    assert cli.main(["--export-policy", run_dir, policy]) == 0
    return run_dir, policy


def test_a_policy_file_holds_the_acting_networks_and_normalisers_alone(trained):
    run_dir, policy = trained
    saved = runlog.load_checkpoint(policy)
    assert saved["kind"] == "policy" and set(saved["agent"]) == {"actor", "actor_targ", "o_norm", "g_norm"}
    assert saved["config"] == runlog.load_checkpoint(run_dir)["config"]
    assert os.path.getsize(policy) < os.path.getsize(os.path.join(run_dir, runlog.CHECKPOINT)) / 2


@pytest.mark.parametrize("target_policy", [False, True])
def test_a_policy_file_plays_as_its_checkpoint(trained, target_policy):
    run_dir, policy = trained
    given = {"test_episodes": 20, "seed": 999}
    assert cli.play(policy, given, target_policy) == cli.play(run_dir, given, target_policy)


def test_a_dqn_policy_keeps_its_q_networks(tmp_path):
    run_dir = str(tmp_path / "dqn")
    argv = [a for a in TINY if a != "--no-discrete-bitflip"]
    assert cli.main(argv + ["--run-dir", run_dir]) == 0
    assert cli.main(["--export-policy", run_dir, str(tmp_path / "p.pt")]) == 0
    assert set(runlog.load_checkpoint(str(tmp_path / "p.pt"))["agent"]) == {"q", "q_targ", "o_norm", "g_norm"}


def one_line_error(*args):
    out = subprocess.run([sys.executable, os.path.join(ROOT, "oe.py"), *args], capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 2 and out.stderr.count("\n") == 1, out.stderr
    return out.stderr


def test_a_policy_file_is_never_overwritten_resumed_or_diagnosed(trained):
    run_dir, policy = trained
    assert "never overwritten" in one_line_error("--export-policy", run_dir, policy)
    assert "is a policy file" in one_line_error("--resume", policy)
    out = subprocess.run([sys.executable, os.path.join(ROOT, "diagnose.py"), policy], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 2 and "is a policy file" in out.stderr


def test_a_checkpoint_without_the_networks_that_act_is_refused_not_played_fresh(trained, tmp_path):
    run_dir, _ = trained
    ckpt = runlog.load_checkpoint(run_dir)
    for kept in ({}, {"actor": ckpt["agent"]["actor"]}):
        path = str(tmp_path / f"partial{len(kept)}.pt")
        torch.save({**ckpt, "agent": kept}, path)
        assert "has no policy to play" in one_line_error("--play", path)


def shipped_policies() -> list[tuple[str, str, float]]:
    """(file, 'actor' or 'target policy', figure) of every play that policies/README.md gives."""
    import re
    table = open(os.path.join(ROOT, "policies", "README.md")).read()
    plays = []
    for name, figures in re.findall(r"^\| `([\w-]+\.pt)` \|.*\| ([^|]*) \|$", table, re.M):
        plays += [(name, who, float(x)) for who, x in re.findall(r"(actor|target policy) ([01]\.\d+)", figures)]
    return plays


def test_every_shipped_policy_file_is_listed_with_its_play():
    files = sorted(f for f in os.listdir(os.path.join(ROOT, "policies")) if f.endswith(".pt"))
    assert files and sorted({name for name, _, _ in shipped_policies()}) == files


@pytest.mark.parametrize("name, who, figure", shipped_policies())
def test_a_shipped_policy_plays_what_its_page_says_on_200_unseen_episodes(name, who, figure):
    path = os.path.join(ROOT, "policies", name)
    assert os.path.getsize(path) < 5e6
    result = cli.play(path, {"test_episodes": 200, "seed": 999}, target_policy=who == "target policy")
    assert abs(result["success"] - figure) <= 0.05, result      # within the binomial error of 200 episodes
