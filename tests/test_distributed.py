"""Data-parallel training with torchrun: 2 workers on this machine (loopback only)."""
import os
import subprocess
import sys

import torch

HERE = os.path.dirname(os.path.abspath(__file__))


def test_two_torchrun_workers_end_identical_and_share_normaliser_statistics(tmp_path):
    r = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
                        os.path.join(HERE, "dp_worker.py"), str(tmp_path)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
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
