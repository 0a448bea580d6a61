"""Stage 2's table (README.md here, between the stack2-confirm markers): per variant and seed, the
5-evaluation mean of test success at 300k, 500k and 1M env steps and the best 5-evaluation mean of the
run (with where it ends), of the actor (the paper's and
baselines' evaluation) and of the target policy (the Polyak-averaged actor, --test-target-policy;
'-' where a run did not test it), then per variant the median over seeds at 1M (or the furthest
mark every seed has reached).  python results/stack2_confirm/table.py [--write]"""
import csv
import os
import statistics
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(os.path.dirname(HERE)))
import plot_results  # noqa: E402  (the repository's results tables)
VARIANTS = {  # folder: the variant's flags on top of run.sh's common ones
    "margin1-lra3e-4": "--qfilter-margin 1 --lr-actor 3e-4",
    "no-qfilter-lra3e-4": "--no-qfilter --lr-actor 3e-4",
    "bc-only-lra3e-4": "--bc-only --lr-actor 3e-4",
    "bc-only-lra3e-4-wd0.1": "--bc-only --lr-actor 3e-4 --actor-weight-decay 0.1",
    "margin1-lra3e-4-wd0.1": "--qfilter-margin 1 --lr-actor 3e-4 --actor-weight-decay 0.1",
    "no-qfilter-lra3e-4-wd0.1": "--no-qfilter --lr-actor 3e-4 --actor-weight-decay 0.1",
    "margin1-lra3e-4-wd0.1-tnoise0.2": "--qfilter-margin 1 --lr-actor 3e-4 --actor-weight-decay 0.1 --target-noise 0.2",
    "no-qfilter-lra3e-4-wd0.1-tnoise0.2": "--no-qfilter --lr-actor 3e-4 --actor-weight-decay 0.1 --target-noise 0.2",
    "oe": "(none: the paper's form, defaults, fp32 on every machine)",
    "margin1-lra3e-4-wd0.1-tnoise0.2-bchl500k": "--qfilter-margin 1 --lr-actor 3e-4 --actor-weight-decay 0.1 --target-noise 0.2 "
                                                "--bc-half-life 500000",
    "margin1-lra1e-4-wd0.1-tnoise0.2": "--qfilter-margin 1 --lr-actor 1e-4 --actor-weight-decay 0.1 --target-noise 0.2",
}
MARKS = (300_000, 500_000, 1_000_000)


def table() -> str:
    lines = ["| variant | flags | seed | actor: 5-eval mean at 300k / 500k / 1M | actor: best (where) "
             "| target policy: at 300k / 500k / 1M | target policy: best (where) | env steps so far |",
             "|---|---|---:|---:|---:|---:|---:|---:|"]
    medians = []
    for variant, flags in VARIANTS.items():
        folder = os.path.join(HERE, variant)
        if not os.path.isdir(folder):
            continue                                    # queued, not yet run
        runs = {}
        for name in sorted(f for f in os.listdir(folder) if f.endswith(".csv")):
            with open(os.path.join(folder, name)) as f:
                runs[name[4:-4]] = list(csv.DictReader(f))
        for seed, rows in runs.items():
            actor, target = (" / ".join(plot_results.shown(plot_results.window_mean(rows, column, m))
                                        for m in MARKS) for column in ("test_success", "test_success_target"))
            best_actor, best_target = (plot_results.best_window(rows, c)
                                       for c in ("test_success", "test_success_target"))
            lines.append(f"| `{variant}` | `{flags}` | {seed} | {actor} | {best_actor} | {target} "
                         f"| {best_target} | {int(rows[-1]['env_steps']):,} |")
        reached = [m for m in MARKS if all(int(r[-1]["env_steps"]) >= m for r in runs.values())]
        if reached:
            m = reached[-1]
            for column, who in (("test_success", "actor"), ("test_success_target", "target policy")):
                values = [plot_results.window_mean(r, column, m) for r in runs.values()]
                values = [v for v in values if v is not None]
                if values:
                    medians.append(f"- `{variant}`, {who}: median over {len(values)} seed(s) at {m // 1000}k: "
                                   f"{statistics.median(values):.2f} ({', '.join(f'{v:.2f}' for v in values)})")
    return "\n".join(lines + [""] + medians)


if __name__ == "__main__":
    text = table()
    if "--write" in sys.argv:
        plot_results.write_between_markers(os.path.join(HERE, "README.md"), "stack2-confirm", text)
    print(text)
