"""Short seeded learning runs: HER solves what DDPG alone cannot, and FetchReach is learnt fast."""
import csv
import os

import cli

# DDPG + HER on 10 bits, 64x2 networks so that it runs in a couple of minutes on one core;
# future relabelling (final does not solve n = 10 with DDPG in this budget, see README).
BITFLIP = ["--env", "BitFlip", "--n-bits", "10", "--epochs", "16", "--hidden", "64", "--layers", "2",
           "--her-strategy", "future", "--test-episodes", "20", "--seed", "0", "--no-progress"]


def success_curve(run_dir):
    with open(os.path.join(run_dir, "progress.csv")) as f:
        return [float(r["test_success"]) for r in csv.DictReader(f)]


def test_her_solves_10_bit_flipping_and_ddpg_alone_does_not(tmp_path):
    cli.main(BITFLIP + ["--run-dir", str(tmp_path / "her")])
    cli.main(BITFLIP + ["--no-her", "--run-dir", str(tmp_path / "ddpg")])
    her, ddpg = success_curve(tmp_path / "her"), success_curve(tmp_path / "ddpg")
    assert max(her[-3:]) >= 0.9 and min(her[-3:]) >= 0.8, her
    assert max(ddpg) <= 0.1, ddpg


def test_fetch_reach_reaches_90_percent_within_a_few_epochs(tmp_path):
    cli.main(["--env", "FetchReach", "--epochs", "5", "--cycles", "10", "--test-episodes", "20", "--seed", "0",
             "--no-progress", "--run-dir", str(tmp_path / "reach")])
    assert max(success_curve(tmp_path / "reach")) >= 0.9
