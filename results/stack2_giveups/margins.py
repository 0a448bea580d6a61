"""Could a wider Q-filter margin drop the give-up rows? On a checkpoint's critic and actor, the margin
Q(s, a_D) - Q(s, pi(s)) over the successful demos' rows and over the failed demos' give-up rows
(diagnose.give_up_rows): its quantiles, and what a filter of margin m (1[Q(s,a_D) + m > Q(s,pi(s))], in critic
units: `--qfilter-margin k` is m = k sigma_D) keeps of each.

    python results/stack2_giveups/margins.py CKPT... [--margins 0 0.005 0.01 0.02 0.05 0.1]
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


def margins_by_group(run: oe.Run) -> dict:
    """The margin of every successful demo row and of every give-up row (groups with no rows left out),
    on the run's networks."""
    x, a = diagnose.demo_rows(run)
    with torch.no_grad():
        margin = (run.agent.critic(x, a) - run.agent.critic(x, run.agent.actor(x))).numpy()
    shape = run.demos.u.shape[:2]
    margin = margin.reshape(shape)
    success = np.broadcast_to(run.demos.success[:, None].astype(bool), shape)
    gave_up = diagnose.give_up_rows(run.demos.u, run.demos.success)
    groups = {"successful demos": margin[success], "give-up rows": margin[gave_up]}
    return {name: m for name, m in groups.items() if m.size}


def table(rows: dict, margins: list) -> str:
    lines = ["| checkpoint | rows | quantiles " + " / ".join(f"{q}" for q in QUANTILES) + " % | "
             + " | ".join(f"m = {m:g}" for m in margins) + " |", "|---|---|---|" + "---:|" * len(margins)]
    for path, groups in rows.items():
        for name, margin in groups.items():
            quantiles = " / ".join(f"{v:+.3f}" for v in np.percentile(margin, QUANTILES))
            kept = " | ".join(f"{np.mean(oe.q_filter_mask(torch.from_numpy(margin), torch.zeros(1), m).numpy()):.2f}"
                              for m in margins)
            lines.append(f"| {path} | {name} ({len(margin)}) | {quantiles} | {kept} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoints", nargs="+")
    p.add_argument("--margins", type=float, nargs="+", default=[0, 0.005, 0.01, 0.02, 0.05, 0.1])
    args = p.parse_args(argv)
    print(table({path: margins_by_group(diagnose.restore(path)) for path in args.checkpoints}, args.margins))
    return 0


if __name__ == "__main__":
    sys.exit(cli.cli(main))
