"""Short seeded learning runs: HER solves what DDPG alone cannot, and FetchReach is learnt fast."""
import csv
import os

import cli

# The HER paper's toy as it learnt it: DQN with HER `final` on 15 bits, where DQN alone never sees a
# reward; a 256-unit hidden layer, 12 epochs of 1,500 env steps.
BITFLIP15 = ["--env", "BitFlip", "--n-bits", "15", "--epochs", "12", "--hidden", "256", "--layers", "1",
             "--her-strategy", "final", "--test-episodes", "20", "--seed", "0", "--no-progress"]
# DDPG + HER on 10 bits (the continuous form of the toy), 64x2 networks so that it runs in a couple of
# minutes on one core; future relabelling (final does not solve n = 10 with DDPG in this budget, see README).
BITFLIP = ["--env", "BitFlip", "--no-discrete-bitflip", "--n-bits", "10", "--epochs", "16", "--hidden", "64",
           "--layers", "2", "--her-strategy", "future", "--test-episodes", "20", "--seed", "0", "--no-progress"]


def success_curve(run_dir):
    with open(os.path.join(run_dir, "progress.csv")) as f:
        return [float(r["test_success"]) for r in csv.DictReader(f)]


# Each claim is its own test (HER solves it; the same budget without HER does not), so that pytest's
# workers (-n 2, pytest.ini) run the two halves side by side.

def test_dqn_with_her_final_solves_15_bits(tmp_path):
    cli.main(BITFLIP15 + ["--run-dir", str(tmp_path / "her")])
    her = success_curve(tmp_path / "her")
    assert her[-1] >= 0.9, her


def test_dqn_alone_never_solves_15_bits_in_the_same_budget(tmp_path):
    cli.main(BITFLIP15 + ["--no-her", "--run-dir", str(tmp_path / "dqn")])
    dqn = success_curve(tmp_path / "dqn")
    assert max(dqn) <= 0.1, dqn


def test_ddpg_with_her_solves_10_bit_flipping(tmp_path):
    cli.main(BITFLIP + ["--run-dir", str(tmp_path / "her")])
    her = success_curve(tmp_path / "her")
    assert max(her[-3:]) >= 0.9 and min(her[-3:]) >= 0.8, her


def test_ddpg_alone_never_solves_10_bit_flipping_in_the_same_budget(tmp_path):
    cli.main(BITFLIP + ["--no-her", "--run-dir", str(tmp_path / "ddpg")])
    ddpg = success_curve(tmp_path / "ddpg")
    assert max(ddpg) <= 0.1, ddpg


def test_fetch_reach_reaches_90_percent_within_a_few_epochs(tmp_path):
    cli.main(["--env", "FetchReach", "--epochs", "5", "--cycles", "10", "--test-episodes", "20", "--seed", "0",
             "--no-progress", "--run-dir", str(tmp_path / "reach")])
    assert max(success_curve(tmp_path / "reach")) >= 0.9
