"""How brittle is a saved stacking policy to the training noise? It plays --episodes episodes from the same
initial states (env seeds of `oe.py --play CKPT --seed 999`) at each Gaussian action noise std of --noise, with no
random actions, as a training episode at `--random-eps 0 --noise-eps STD` would act (std 0: the test episodes).

    python results/stack3/noise_play.py CKPT [--target-policy] [--noise 0 0.01 0.02 0.05] [--episodes 40]

Which noise to train with when the agent's own successes are to join R_D (`oe.py --self-imitation`)."""
import argparse
import dataclasses
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
import cli  # noqa: E402
import oe  # noqa: E402

TEST_SEED = 999          # the plays' seed (`oe.py --play CKPT --seed 999`), none a run trained on


def success_at_noise(path: str, ckpt: dict, noise: float, episodes: int, target_policy: bool) -> float:
    cfg = dataclasses.replace(oe.Config(**ckpt["config"]), demos="none", bc_only=False, random_eps=0.0,
                              noise_eps=noise, seed=TEST_SEED)
    run = oe.Run(cfg)
    cli.load_agent(run, ckpt, path, target_policy)
    success = []
    while len(success) < episodes:       # the test envs: the same initial states for every std
        success.extend(oe.rollout(run.eval_envs, run.agent, run.dims, run.rng, explore=noise > 0)[1]["success"])
    return float(np.mean(success[:episodes]))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoint")
    p.add_argument("--target-policy", action="store_true", help="the target (Polyak-averaged) actor acts")
    p.add_argument("--noise", type=float, nargs="+", default=[0.0, 0.01, 0.02, 0.05])
    p.add_argument("--episodes", type=int, default=40)
    args = p.parse_args(argv)
    ckpt = cli.checkpoint_for(args.checkpoint, {})
    print(f"| checkpoint | policy | noise std | success of {args.episodes} episodes |\n|---|---|---:|---:|")
    for noise in args.noise:
        s = success_at_noise(args.checkpoint, ckpt, noise, args.episodes, args.target_policy)
        print(f"| {os.path.basename(args.checkpoint)} | {'target' if args.target_policy else 'actor'} | {noise:g} | "
              f"{s:.3f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(cli.cli(main))
