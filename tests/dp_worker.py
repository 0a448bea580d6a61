"""One data-parallel worker for test_distributed.py: `torchrun ... tests/dp_worker.py OUT_DIR`."""
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import torch  # noqa: E402

import runlog  # noqa: E402
import oe  # noqa: E402

out = sys.argv[1]
torch.distributed.init_process_group("gloo")
cfg = oe.Config(env="BitFlip", discrete_bitflip=False, n_bits=4, demos="none", epochs=2, cycles=2, optim_steps=3,
                hidden=16, layers=1, test_episodes=2, her_strategy="future", run_dir=os.path.join(out, "run"), progress=False)
run = oe.train(cfg)
agent = run.agent
torch.save({"params": {f"{name}.{k}": v for name in ("actor", "critic", "actor_targ", "critic_targ")
                       for k, v in getattr(agent, name).state_dict().items()},
            "o_count": agent.o_norm.count, "o_sum": torch.from_numpy(agent.o_norm.sum),
            "buffer_o": torch.from_numpy(run.buffer.data["o"][:run.buffer.size]),
            "env_steps": run.env_steps, "local_transitions": run.buffer.size * run.dims["T"]},
           os.path.join(out, f"rank{run.rank}.pt"))
# an exact resume with 2 workers: 1 epoch, then resumed to 2, ends as the uninterrupted run did
split = oe.dataclasses.replace(cfg, epochs=1, run_dir=os.path.join(out, "split"))
oe.train(split)
resumed = oe.train(oe.dataclasses.replace(split, epochs=2), resume=runlog.load_checkpoint(split.run_dir))
torch.save({name: getattr(resumed.agent, name).state_dict() for name in ("actor", "critic")} |
           {"buffer_o": torch.from_numpy(resumed.buffer.data["o"][:resumed.buffer.size])},
           os.path.join(out, f"resumed{run.rank}.pt"))
torch.distributed.destroy_process_group()
