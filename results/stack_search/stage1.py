"""The campaign's stage-1 table (results/stack_search/README.md, between the campaign-stage1 markers):
for each arm and seed, the 5-evaluation mean of test success at 100k, 200k, 300k, 500k and 1M env steps (of
the actor, and of the target policy where the run tested it with --test-target-policy), the share of demo
rows the Q-filter kept (mean over the run: 1.00 means it filtered nothing) and the steps run so far, read
from the committed curves (the paper's form, --no-qfilter and BC alone from results/stack2, fp32 at the
search's settings, as references).  python results/stack_search/stage1.py [--write]"""
import csv
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(os.path.dirname(HERE)))
import plot_results  # noqa: E402  (the repository's results tables)
ARMS = {  # arm folder, from here: (flags beyond the search's common ones, precision)
    "../stack2/oe": ("(the paper's form)", "fp32"),
    "../stack2/no-qfilter": ("--no-qfilter", "fp32"),
    "../stack2/bc-only": ("--bc-only", "fp32"),
    "qfilter-margin1": ("--qfilter-margin 1", "bf16"),
    "margin1-fp32": ("--qfilter-margin 1", "fp32"),
    "margin1-lra3e-4-fp32": ("--qfilter-margin 1 --lr-actor 3e-4", "fp32"),
    "margin1-lra1e-4-fp32": ("--qfilter-margin 1 --lr-actor 1e-4", "fp32"),
    "margin1-lrc3e-4-fp32": ("--qfilter-margin 1 --lr-critic 3e-4", "fp32"),
    "bc-only-lra3e-4-fp32": ("--bc-only --lr-actor 3e-4", "fp32"),
    "no-qfilter-lra3e-4-fp32": ("--no-qfilter --lr-actor 3e-4", "fp32"),
    "lra3e-4-fp32": ("--lr-actor 3e-4 (the paper's filter)", "fp32"),
    "bc-only-lra3e-4-wd0.1": ("--bc-only --lr-actor 3e-4 --actor-weight-decay 0.1", "fp32"),
    "bc-only-lra3e-4-wd0.01": ("--bc-only --lr-actor 3e-4 --actor-weight-decay 0.01", "fp32"),
    "margin1-lra3e-4-wd0.1": ("--qfilter-margin 1 --lr-actor 3e-4 --actor-weight-decay 0.1", "fp32"),
    "margin1-lra3e-4-wd0.1-bchl500k": ("--qfilter-margin 1 --lr-actor 3e-4 --actor-weight-decay 0.1 "
                                       "--bc-half-life 500000", "fp32"),
    "margin1-lra3e-4-wd0.1-tnoise0.2": ("--qfilter-margin 1 --lr-actor 3e-4 --actor-weight-decay 0.1 "
                                        "--target-noise 0.2", "fp32"),
    "margin1-lra3e-4-wd0.1-lrc3e-4": ("--qfilter-margin 1 --lr-actor 3e-4 --actor-weight-decay 0.1 "
                                      "--lr-critic 3e-4", "fp32"),
    "margin1-lra3e-4-wd0.1-polyak0.98": ("--qfilter-margin 1 --lr-actor 3e-4 --actor-weight-decay 0.1 "
                                         "--polyak 0.98", "fp32"),
}
MARKS = (100_000, 200_000, 300_000, 500_000, 1_000_000)


def kept_share(rows) -> str:
    """Mean share of the demo rows the Q-filter kept over the run's epochs; '-' for BC alone (no filter)."""
    kept = [float(r["qfilter_accept"]) for r in rows if r["qfilter_accept"] not in ("", "nan")]
    return f"{sum(kept) / len(kept):.3f}" if kept else "-"


def table() -> str:
    lines = ["| arm | flags | precision | seed | 5-eval mean at 100k / 200k / 300k / 500k / 1M "
             "| target policy, the same | demo rows kept | env steps so far |",
             "|---|---|---|---:|---:|---:|---:|---:|"]
    for arm, (flags, precision) in ARMS.items():
        if not os.path.isdir(os.path.join(HERE, arm)):
            continue                                    # queued, not yet run
        for name in sorted(f for f in os.listdir(os.path.join(HERE, arm)) if f.endswith(".csv")):
            with open(os.path.join(HERE, arm, name)) as f:
                rows = list(csv.DictReader(f))
            actor, target = ([plot_results.window_mean(rows, column, m) for m in MARKS]
                             for column in ("test_success", "test_success_target"))
            actor, target = (" / ".join(map(plot_results.shown, means)) if means != [None] * len(MARKS) else "-"
                             for means in (actor, target))      # '-': a run without --test-target-policy
            lines.append(f"| `{arm}` | `{flags}` | {precision} | {name[4:-4]} | {actor} | {target} "
                         f"| {kept_share(rows)} | {int(rows[-1]['env_steps']):,} |")
    return "\n".join(lines)


if __name__ == "__main__":
    text = table()
    if "--write" in sys.argv:
        plot_results.write_between_markers(os.path.join(HERE, "README.md"), "campaign-stage1", text)
    print(text)
