"""Figure 1 of the HER paper from results/bitflip_fig1: final test success (mean of the last 3
evaluations) against the number of bits n, median over seeds with min-max bars, per variant.

    python results/bitflip_fig1/figure.py      # writes results/bitflip_fig1/figure1.png and summary.md
"""
import glob
import os
import re
import sys

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(os.path.dirname(HERE)))
import plot_results  # noqa: E402

LAST = 3                      # evaluations averaged for a run's final success
VARIANTS = {"final": "DQN + HER (final)", "future": "DQN + HER (future)", "no-her": "DQN alone"}


def final_success(budgets: dict | None = None) -> dict:
    """variant -> n -> [final success of each seed]; budgets (if given) gets n -> [(env steps, wall s)]."""
    out = {}
    for d in sorted(glob.glob(os.path.join(HERE, "n*-*"))):
        n, variant = re.match(r"n(\d+)-(.+)", os.path.basename(d)).groups()
        for csv in sorted(glob.glob(os.path.join(d, "seed*.csv"))):
            run = plot_results.read(csv)
            out.setdefault(variant, {}).setdefault(int(n), []).append(float(run["test_success"][-LAST:].mean()))
            if budgets is not None:
                budgets.setdefault(int(n), []).append((run["env_steps"][-1], run["wall_s"][-1]))
    return out


def main():
    from matplotlib.figure import Figure
    budgets = {}
    results = final_success(budgets)
    fig = Figure(figsize=(6, 4))
    ax = fig.subplots()
    lines = ["| n | env steps per run | " + " | ".join(VARIANTS[v] for v in VARIANTS if v in results) + " |",
             "|---:|---:|" + "---:|" * sum(v in results for v in VARIANTS)]
    ns = sorted({n for r in results.values() for n in r})
    for v, label in VARIANTS.items():
        if v not in results:
            continue
        xs = [n for n in ns if n in results[v]]
        med = [np.median(results[v][n]) for n in xs]
        lo = [med[i] - min(results[v][n]) for i, n in enumerate(xs)]
        hi = [max(results[v][n]) - med[i] for i, n in enumerate(xs)]
        ax.errorbar(xs, med, yerr=[lo, hi], marker="o", capsize=3, label=label)
    for n in ns:
        cells = []
        for v in VARIANTS:
            if v in results:
                s = results[v].get(n)
                cells.append(f"{np.median(s):.2f} ({len(s)} seeds: {', '.join(f'{x:.2f}' for x in s)})" if s else "")
        steps = sorted({int(b[0]) for b in budgets[n]})
        lines.append(f"| {n} | {', '.join(f'{x:,}' for x in steps)} | " + " | ".join(cells) + " |")
    ax.set(xlabel="number of bits n", ylabel=f"test success (last {LAST} evaluations)", ylim=(-0.05, 1.05),
           title="Bit-flipping (HER paper, Fig. 1), median and range over seeds")
    ax.legend()
    fig.tight_layout()
    fig.savefig(os.path.join(HERE, "figure1.png"), dpi=120)
    wall = sum(b[1] for runs in budgets.values() for b in runs)
    lines += ["", f"{sum(len(r) for r in budgets.values())} runs, {wall / 3600:.1f} h of training in all (wall_s of "
              f"each CSV, one core each, other runs sharing the machine); the last {LAST} evaluations of 20 test "
              f"episodes give a run's final success."]
    with open(os.path.join(HERE, "summary.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
