"""Does the actor overfit its 100 demonstrations? For each checkpoint, the mean squared action error
||pi(s) - a_D||^2 (per step, summed over the 4 action dimensions) of the actor and of its target policy on
the run's own demonstrations and on demonstrations it never saw (the same scripted demonstrator from
other reset seeds, or those of --heldout FILE past its first --skip), by thirds of the episode.
    python results/stack_search/heldout_bc.py CKPT... [--heldout-seed 7777 --episodes 100]
    python results/stack_search/heldout_bc.py CKPT... --heldout FILE --skip 100
(demos.py's files of seed 2018 begin with the 100-demo file's episodes, so a larger one with --skip 100 holds
the demonstrator on layouts the run never saw.)"""
import argparse
import dataclasses
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
import cli  # noqa: E402
import demos  # noqa: E402
import errors  # noqa: E402
import runlog  # noqa: E402
import oe  # noqa: E402

THIRDS = 3


def action_errors(agent, d) -> np.ndarray:
    """(T,): mean over episodes of ||pi(s_t) - a_t||^2 along the demonstrations d."""
    E, T = d.u.shape[:2]
    with torch.no_grad():
        pi = agent.actor(agent.inputs(d.o[:, :T].reshape(E * T, -1), d.g.reshape(E * T, -1))).numpy()
    return np.square(pi - d.u.reshape(E * T, -1)).sum(-1).reshape(E, T).mean(0)


def heldout_demos(path: str, gid: str, dims: dict, skip: int):
    """The demos of the file at path past its first `skip` episodes (those a run trained on), or one line why not."""
    d = demos.load(path, gid, dims)
    if len(d.u) <= skip:
        raise errors.UsageError(f"{path} has {len(d.u)} episodes: none held out past the first {skip}")
    return d.subset(slice(skip, None))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--heldout-seed", type=int, default=7777)
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--heldout", help="instead, the held-out demos are this file's episodes past its first --skip")
    p.add_argument("--skip", type=int, default=0)
    args = p.parse_args(argv)
    first = runlog.load_checkpoint(args.checkpoints[0])
    gid = first["env_id"]
    heldout_path = args.heldout or f"demos/{gid}-{args.episodes}-seed{args.heldout_seed}-heldout.npz"
    if not os.path.exists(heldout_path) and not args.heldout:
        demos.save(heldout_path, *demos.record(gid, args.episodes, seed=args.heldout_seed))
    where = f"{os.path.basename(args.heldout)} past {args.skip}" if args.heldout else f"seed {args.heldout_seed}"
    print(f"| checkpoint | policy | own demos: thirds of the episode | held-out demos ({where}) | held-out / own |")
    print("|---|---|---:|---:|---:|")
    heldout = heldout_demos(heldout_path, gid, first["dims"], args.skip)
    for path in args.checkpoints:
        ckpt = runlog.load_checkpoint(path)
        if ckpt["env_id"] != gid:
            raise errors.UsageError(f"{path} is a {ckpt['env_id']} checkpoint; the held-out demos are {gid}'s "
                                f"(the first checkpoint's): give checkpoints of one env")
        cfg = dataclasses.replace(oe.Config(**ckpt["config"]), demos="none")
        own_cfg = dataclasses.replace(cfg, demos=ckpt["config"]["demos"])
        demos.ensure_cached(own_cfg)  # a fresh checkout has no demos/ cache: the run's own demos are made again
        own = oe.demos_for_run(own_cfg, ckpt["dims"])
        for target in (False, True):
            run = oe.Run(cfg)
            cli.load_agent(run, ckpt, path)
            if target:
                run.agent.actor.load_state_dict(run.agent.actor_targ.state_dict())
            e_own, e_held = action_errors(run.agent, own), action_errors(run.agent, heldout)
            thirds = lambda e: " / ".join(f"{x.mean():.4f}" for x in np.array_split(e, THIRDS))  # noqa: E731
            print(f"| {os.path.basename(path)} | {'target' if target else 'actor'} | {thirds(e_own)} | "
                  f"{thirds(e_held)} | {e_held.mean() / e_own.mean():.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(cli.cli(main))
