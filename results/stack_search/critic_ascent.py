"""Is the critic's gradient one to follow? From a checkpoint, the actor alone trains on for --steps updates
against the frozen critic, the RL term weighted m times lambda1 for each m of --rl-scales (m = 0: cloning
alone), on minibatches drawn as training draws them and with the run's own Q-filter, then plays
--test-episodes test episodes from env seeds no run trained on (the same episodes for every m).

    python results/stack_search/critic_ascent.py CKPT [--steps 2000 --rl-scales 0 1 10 100]
        [--heldout DEMOS --skip 100 [--test-episodes 0]]

If success rises with m, the critic's gradient improves the cloned policy and the paper's lambda1 is too
small to use it; if it falls, the critic is not accurate enough to follow yet. Each m starts from the
checkpoint's actor and its optimiser state; the critic and the target networks stay as they were saved.
With --heldout FILE, each m's actor is also scored on the file's demos past its first --skip (heldout_bc.py):
does following the critic move the actor toward the demonstrator's actions on new layouts, or away?"""
import argparse
import dataclasses
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
import cli  # noqa: E402
import diagnose  # noqa: E402
import oe  # noqa: E402
from results.stack_search.heldout_bc import action_errors, heldout_demos  # noqa: E402

TEST_SEED = 999          # the plays' env seeds (`oe.py --play CKPT --seed 999`), none a run trained on


def ascend(path: str, rl_scale: float, steps: int, seed: int) -> oe.Agent:
    """The checkpoint's agent after `steps` actor updates at lambda1 * rl_scale, the critic frozen (its
    optimiser's learning rate 0, so that Agent.update's actor step is the training one, unchanged)."""
    run = diagnose.restore(path)
    agent = run.agent
    agent.cfg = dataclasses.replace(agent.cfg, lambda1=agent.cfg.lambda1 * rl_scale)
    for group in agent.critic_opt.param_groups:
        group["lr"] = 0.0
    critic_before = [p.detach().clone() for p in agent.critic.parameters()]
    rng = np.random.default_rng(seed)
    for _ in range(steps):
        agent.update(oe.sample_minibatch(run.cfg, run.buffer, run.demo_buf, run.reward_fn, rng))
    assert all(torch.equal(a, b) for a, b in zip(critic_before, agent.critic.parameters())), "critic moved"
    agent.refresh_acting_weights()
    return agent


def play(path: str, agent: oe.Agent, n_episodes: int) -> dict:
    """n_episodes test episodes of agent's actor, as `oe.py --play CKPT --seed 999` plays the checkpoint's."""
    ckpt = {**cli.checkpoint_for(path, {}), "agent": agent.state_dict()}
    result = cli.play_checkpoint(ckpt, path, {"test_episodes": n_episodes, "seed": TEST_SEED})
    return {"success": result["success"], "blocks": result.get("blocks_in_place", [])}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoint")
    p.add_argument("--steps", type=int, default=2000, help="actor updates (one epoch of training: 50 x 40)")
    p.add_argument("--rl-scales", type=float, nargs="+", default=[0, 1, 10, 100])
    p.add_argument("--test-episodes", type=int, default=200)
    p.add_argument("--seed", type=int, default=0, help="of the minibatches")
    p.add_argument("--heldout", help="a demo file: the actor's squared action error on its episodes past --skip")
    p.add_argument("--skip", type=int, default=0, help="with --heldout: its first episodes, the run's own demos")
    args = p.parse_args(argv)
    ckpt = cli.checkpoint_for(args.checkpoint, {})
    heldout = heldout_demos(args.heldout, ckpt["env_id"], ckpt["dims"], args.skip) if args.heldout else None
    print(f"| checkpoint | RL term weight | actor updates, critic frozen | success of {args.test_episodes} "
          f"test episodes | blocks in place |" + (" squared action error on held-out demos |" if heldout else ""))
    print("|---|---:|---:|---:|---|" + ("---:|" if heldout else ""))
    for m in args.rl_scales:
        agent = ascend(args.checkpoint, m, args.steps, args.seed)
        result = (play(args.checkpoint, agent, args.test_episodes) if args.test_episodes
                  else {"success": float("nan"), "blocks": []})
        blocks = " / ".join(f"{b:.2f}" for b in result["blocks"])
        errors = f" {action_errors(agent, heldout).mean():.4f} |" if heldout else ""
        print(f"| {os.path.basename(args.checkpoint)} | {m:g} lambda1 | {args.steps} | {result['success']:.3f} | "
              f"{blocks} |{errors}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(cli.cli(main))
