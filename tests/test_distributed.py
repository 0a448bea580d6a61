"""Data-parallel training with torchrun: 2 workers on this machine (loopback only)."""
import os
import subprocess
import sys

import pytest
import torch

HERE = os.path.dirname(os.path.abspath(__file__))


@pytest.fixture(scope="module")
def two_workers(tmp_path_factory):
    """One torchrun of tests/dp_worker.py with 2 workers; its output folder."""
    out = tmp_path_factory.mktemp("dp")
    r = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
                        os.path.join(HERE, "dp_worker.py"), str(out)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return out


def test_two_torchrun_workers_end_identical_and_share_normaliser_statistics(two_workers):
    tmp_path = two_workers
    ranks = [torch.load(tmp_path / f"rank{i}.pt", weights_only=True) for i in (0, 1)]
    for k, v in ranks[0]["params"].items():
        assert torch.equal(v, ranks[1]["params"][k]), k                  # gradients were averaged
    assert not torch.equal(ranks[0]["buffer_o"], ranks[1]["buffer_o"])  # each worker its own data
    local = [rk["local_transitions"] for rk in ranks]
    # the normaliser counted both workers' transitions (the first update of each cycle is
    # the episodes' transitions, so its count is the sum of both buffers' contents)
    assert ranks[0]["o_count"] == ranks[1]["o_count"] == sum(local)
    assert torch.equal(ranks[0]["o_sum"], ranks[1]["o_sum"])
    assert ranks[0]["env_steps"] == ranks[1]["env_steps"] == sum(local)
    assert os.listdir(tmp_path / "run") and not (tmp_path / "run" / "rank1").exists()


def test_a_two_worker_run_resumes_exactly_each_worker_with_its_own_buffer(two_workers):
    tmp_path = two_workers
    for i in (0, 1):
        whole = torch.load(tmp_path / f"rank{i}.pt", weights_only=True)
        resumed = torch.load(tmp_path / f"resumed{i}.pt", weights_only=True)
        assert torch.equal(whole["buffer_o"], resumed["buffer_o"]), f"rank {i}'s buffer"
        for k, v in resumed["actor"].items():
            assert torch.equal(whole["params"][f"actor.{k}"], v), f"rank {i}: actor.{k}"
        for k, v in resumed["critic"].items():
            assert torch.equal(whole["params"][f"critic.{k}"], v), f"rank {i}: critic.{k}"
