"""How well does a saved policy imitate the demonstrator on layouts it never saw? Its squared action error
(L_BC per row: the sum over the action's dimensions of (pi(s) - a_demo)^2) on the demonstrations it trained on
and on held-out ones of the same demonstrator (the episodes of a larger demo file past the first --train).

    python results/stack3/heldout_bc.py DEMOS CKPT... [--train 100] [--target-policy]

With the 1,000-demo file (demos.py, seed 2018: its first 100 episodes are the 100-demo file's), the held-out
error is the demonstrator's actions on 900 new layouts: what 900 more demos would have taught."""
import argparse
import dataclasses
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
import cli  # noqa: E402
import demo_file  # noqa: E402
import oe  # noqa: E402


def imitation_errors(agent, demos, episodes: slice) -> np.ndarray:
    """(episodes, T): the squared action error of the agent's deterministic action at each demo step."""
    o, g, u = demos.o[episodes, :-1], demos.g[episodes], demos.u[episodes]
    e, t = u.shape[:2]
    with torch.no_grad():
        pi = np.tanh(agent.acting_forward(o.reshape(e * t, -1), g.reshape(e * t, -1)))
    return np.square(pi - u.reshape(e * t, -1)).sum(-1).reshape(e, t)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("demos", help="a demo file whose first --train episodes the checkpoints trained on")
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--train", type=int, default=100, help="episodes of the file the runs trained on (first)")
    p.add_argument("--target-policy", action="store_true", help="the target (Polyak-averaged) actor acts")
    args = p.parse_args(argv)
    print(f"| checkpoint | policy | squared action error: {args.train} trained-on demos | held-out demos |"
          "\n|---|---|---:|---:|")
    for path in args.checkpoints:
        ckpt = cli.checkpoint_for(path, {})
        cfg = dataclasses.replace(oe.Config(**ckpt["config"]), demos="none")
        run = oe.Run(cfg)
        cli.load_agent(run, ckpt, path, args.target_policy)
        demos = demo_file.load(args.demos, oe.env_id(cfg.env), run.dims)
        if len(demos.u) <= args.train:
            raise oe.UsageError(f"{args.demos} has {len(demos.u)} episodes: none held out past the first {args.train}")
        seen = imitation_errors(run.agent, demos, slice(0, args.train)).mean()
        held = imitation_errors(run.agent, demos, slice(args.train, None)).mean()
        print(f"| {os.path.basename(path)} | {'target' if args.target_policy else 'actor'} | {seen:.4f} | "
              f"{held:.4f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(cli.cli(main))
