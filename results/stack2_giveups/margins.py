"""Could a wider Q-filter margin drop the give-up rows? On a checkpoint's critic and actor, the margin
Q(s, a_D) - Q(s, pi(s)) over the successful demos' rows and over the failed demos' give-up rows
(diagnose.give_up_rows): its quantiles, and what a filter of margin m (1[Q(s,a_D) + m > Q(s,pi(s))], in critic
units: `--qfilter-margin k` is m = k sigma_D) keeps of each, beside the mean Q(s, a_D) itself. Each row has its
demo's own goal, or with --relabelled the demo's final achieved goal (what HER's `final` gives the rows it
relabels, 4 in 5 of the demo rows of a minibatch at k = 4).

    python results/stack2_giveups/margins.py CKPT... [--margins 0 0.005 0.01 0.02 0.05 0.1] [--relabelled]
"""
import argparse
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
import cli  # noqa: E402
import diagnose  # noqa: E402
import oe  # noqa: E402

QUANTILES = (5, 25, 50, 75, 95)


def margins_by_group(run: oe.Run, relabelled: bool = False) -> dict:
    """Q(s, a_D) and the margin of every successful demo row and of every give-up row (groups with no rows
    left out), on the run's networks; relabelled: each row's goal is its demo's final achieved goal."""
    shape = run.demos.u.shape[:2]
    final = np.repeat(run.demos.ag[:, -1], shape[1], axis=0) if relabelled else None
    x, a = diagnose.demo_rows(run, final)
    with torch.no_grad():
        q_demo = run.agent.critic(x, a)
        margin = (q_demo - run.agent.critic(x, run.agent.actor(x))).numpy().reshape(shape)
    q_demo = q_demo.numpy().reshape(shape)
    masks = diagnose.outcome_masks(run.demos)
    groups = {"successful demos": masks[diagnose.SUCCEEDED], "give-up rows": masks[diagnose.GAVE_UP]}
    return {name: {"q_demo": q_demo[m], "margin": margin[m]} for name, m in groups.items() if m.any()}


def table(rows: dict, margins: list) -> str:
    lines = ["| checkpoint | rows | mean Q(s,a_D) | margin quantiles " + " / ".join(f"{q}" for q in QUANTILES)
             + " % | " + " | ".join(f"m = {m:g}" for m in margins) + " |", "|---|---|---:|---|" + "---:|" * len(margins)]
    for path, groups in rows.items():
        for name, g in groups.items():
            quantiles = " / ".join(f"{v:+.3f}" for v in np.percentile(g["margin"], QUANTILES))
            margin = torch.from_numpy(g["margin"])
            kept = " | ".join(f"{oe.q_filter_mask(margin, torch.zeros(1), m).float().mean():.2f}" for m in margins)
            lines.append(f"| {path} | {name} ({len(margin)}) | {g['q_demo'].mean():.2f} | {quantiles} | {kept} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--margins", type=float, nargs="+", default=[0, 0.005, 0.01, 0.02, 0.05, 0.1])
    p.add_argument("--relabelled", action="store_true", help="each row's goal: its demo's final achieved goal")
    args = p.parse_args(argv)
    print(table({path: margins_by_group(diagnose.restore(path), args.relabelled) for path in args.checkpoints},
                args.margins))
    return 0


if __name__ == "__main__":
    sys.exit(cli.cli(main))
