"""Median learning curves over seeds, and a summary table, for a results folder.

    python plot_results.py results/pick_and_place
    python plot_results.py results/her --only bitflip10 --name bitflip10
    python plot_results.py results/pick_and_place --speedup oe her    # steps to 0.5 and 0.9, ratio
    python plot_results.py results/scale --also results/pick_and_place/oe   # beside another folder's runs

    python plot_results.py results/stack2_confirm --target 0.8 --target-policy   # the target policies' curves too
    python plot_results.py results/stack2_confirm --only margin1 bc-only --smooth 5 --name decay   # some, smoothed
    python plot_results.py results/stack3 --only margin1 no-bc --steps 750000   # runs of any length, to 750k
    python plot_results.py results/stack3 --only margin1 --leave-out margin1-lra1e-4   # some of a prefix's
    python plot_results.py results/stack3 --only her oe --leave-out her-   # 'her' itself, not 'her-...'
    python plot_results.py results/stack2_confirm --finished   # without the seeds still training

reads <folder>/<variant>/seed<k>.csv (progress.csv files of oe.py runs), and writes
<folder>/success.png (median test success over seeds against env steps, with the min-max band) and
<folder>/summary.md (per variant and seed: env steps and wall time until the mean of 5 consecutive
evaluations first reaches the target, 0.9 unless --target, the lowest success after that, and the final success;
then per variant the final success's interquartile mean over seeds with a 95% bootstrap interval, and with
--compare A B the difference A - B with its interval).
"""
from __future__ import annotations

import csv
import glob
import os
import sys

import numpy as np

TARGET = 0.9          # the default success level of the tables (FetchPickAndPlace's goal; --target)
WINDOW = 5            # consecutive evaluations averaged before comparing with TARGET
ORDER = ("oe", "her", "no-bc", "no-qfilter", "no-resets", "bc-only")
TARGET_POLICY_SUFFIX = ", target policy"   # with_target_policies' name for a variant's target-policy curves
LEGEND_COLUMNS_FROM = 8    # legend entries from which the legend below a figure takes two columns


def read(path: str) -> dict:
    """A curve's env steps, test success and wall time; and the target policy's test success where the
    run tested it in every epoch (oe.py --test-target-policy)."""
    with open(path) as f:
        rows = list(csv.DictReader(f))
    run = {k: np.array([float(r[k]) for r in rows]) for k in ("env_steps", "test_success", "wall_s")}
    if rows and all(r.get("test_success_target") not in (None, "", "nan") for r in rows):
        run["test_success_target"] = np.array([float(r["test_success_target"]) for r in rows])
    return run


def with_target_policies(variants: dict) -> dict:
    """Beside each variant, 'VARIANT, target policy': the target policy's curves of its seeds that have one."""
    out = {}
    for name, runs in variants.items():
        out[name] = runs
        tested = {seed: {**r, "test_success": r["test_success_target"]} for seed, r in runs.items()
                  if "test_success_target" in r}
        if tested:
            out[f"{name}{TARGET_POLICY_SUFFIX}"] = tested
    return out


def time_to_target(run: dict, target: float = TARGET) -> tuple[float, float, float] | None:
    """(env steps, wall seconds, lowest success afterwards) when the WINDOW-mean first reaches target."""
    s = run["test_success"]
    for i in range(WINDOW - 1, len(s)):
        if s[i - WINDOW + 1:i + 1].mean() >= target:
            return run["env_steps"][i], run["wall_s"][i], s[i + 1:].min() if i + 1 < len(s) else np.nan
    return None


def load(folder: str) -> dict:
    variants = {}
    for d in sorted(glob.glob(os.path.join(folder, "*", ""))):
        runs = {os.path.basename(p)[4:-4]: read(p) for p in sorted(glob.glob(os.path.join(d, "seed*.csv")))}
        if runs:
            variants[os.path.basename(os.path.dirname(d))] = runs
    return dict(sorted(variants.items(), key=lambda kv: ORDER.index(kv[0]) if kv[0] in ORDER else 99))


def in_flight(folder: str, variant: str, seed: str) -> bool:
    """Whether the seed's run was still training when its curve was committed (results/run.sh's seed file
    says IN FLIGHT): its last evaluation is where it had got to, not its final success."""
    info = os.path.join(folder, variant, f"seed{seed}.txt")
    if not os.path.exists(info):
        return False
    with open(info) as f:
        return "IN FLIGHT" in f.read()


def finished(folder: str, variants: dict) -> dict:
    """The variants of a results folder without their seeds in flight (a variant left with none is left out)."""
    kept = {name: {seed: r for seed, r in runs.items() if not in_flight(folder, name, seed)}
            for name, runs in variants.items()}
    return {name: runs for name, runs in kept.items() if runs}


def up_to(variants: dict, steps: float) -> dict:
    """Every curve cut at `steps` env steps, so that runs of different lengths compare at one budget."""
    return {name: {seed: {k: v[r["env_steps"] <= steps] for k, v in r.items()} for seed, r in runs.items()}
            for name, runs in variants.items()}


def smoothed(success: np.ndarray, window: int) -> np.ndarray:
    """The mean of each `window` consecutive evaluations, placed at the last of them (as the tables'
    WINDOW-eval means); the first window - 1 points average what there is so far."""
    c = np.cumsum(np.insert(np.asarray(success, float), 0, 0.0))
    i = np.arange(1, len(success) + 1)
    return (c[i] - c[np.maximum(i - window, 0)]) / np.minimum(i, window)


def plot(variants: dict, path: str, title: str, references: dict | None = None, target: float = TARGET,
         smooth: int = 1):
    """Median test success over seeds with a min-max band, each seed's curve first averaged over `smooth`
    consecutive evaluations; references: label -> level, drawn as dashed lines (for example a
    demonstrator's own success rate). A variant's target-policy curves take its colour, dashed."""
    from matplotlib import colormaps
    from matplotlib.figure import Figure      # no pyplot: no global backend or figure state touched
    bases = list(dict.fromkeys(name.removesuffix(TARGET_POLICY_SUFFIX) for name in variants))
    palette = colormaps["tab10" if len(bases) <= 10 else "tab20"].colors
    colour = {base: palette[i % len(palette)] for i, base in enumerate(bases)}
    entries = len(variants) + len(references or {})
    columns = 2 if entries >= LEGEND_COLUMNS_FROM else 1
    legend_rows = -(-entries // columns)
    fig = Figure(figsize=(7 + 3 * (columns - 1), 4.5 + 0.22 * legend_rows))
    ax = fig.subplots()
    for name, runs in variants.items():
        n = min(len(r["env_steps"]) for r in runs.values())
        steps = next(iter(runs.values()))["env_steps"][:n]
        s = np.stack([smoothed(r["test_success"][:n], smooth) for r in runs.values()])
        c = colour[name.removesuffix(TARGET_POLICY_SUFFIX)]
        ax.plot(steps, np.median(s, 0), color=c, ls="--" if name.endswith(TARGET_POLICY_SUFFIX) else "-",
                label=f"{name} (median of {len(runs)})")
        ax.fill_between(steps, s.min(0), s.max(0), color=c, alpha=0.12)
    ax.axhline(target, color="grey", lw=0.8, ls=":")
    for label, level in (references or {}).items():
        ax.axhline(level, color="black", lw=1.0, ls="--", label=label)
    ylabel = "test success rate" + (f" ({smooth}-evaluation mean)" if smooth > 1 else "")
    ax.set(xlabel="environment steps", ylabel=ylabel, ylim=(-0.02, 1.02), title=title)
    ax.grid(alpha=0.3)
    # below the axes, not inside them: a curve at 0 (HER alone on stacking) must stay visible
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.12), fontsize="small", frameon=False, ncols=columns)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")     # "tight": the legend below the axes is kept whole
    return fig


def summary(variants: dict, target: float = TARGET) -> str:
    lines = [f"| variant | seed | env steps to {target} ({WINDOW}-eval mean) | wall time | lowest after | "
             f"final (last {WINDOW}) | steps run |", "|---|---|---:|---:|---:|---:|---:|"]
    for name, runs in variants.items():
        for seed, r in runs.items():
            hit = time_to_target(r, target)
            reach = (f"{hit[0]:,.0f} | {hit[1] / 60:.1f} min | {hit[2]:.2f}" if hit else "not reached | | ")
            lines.append(f"| {name} | {seed} | {reach} | {r['test_success'][-WINDOW:].mean():.2f} | "
                         f"{r['env_steps'][-1]:,.0f} |")
    return "\n".join(lines)


BOOTSTRAP_REPS = 10_000      # resamples of the seeds for each interval
CONFIDENCE = 0.95
MIN_SEEDS_FOR_INTERVAL = 2   # a side with fewer has no seed-to-seed spread to resample


def iqm(x, axis: int = -1):
    """Interquartile mean: the mean of the middle 50% of the values (rliable's aggregate; with fewer
    than 4 seeds nothing is trimmed and it is the mean); along `axis` for many samples at once."""
    x = np.sort(np.asarray(x, float), axis=axis)
    n = x.shape[axis]
    cut = int(0.25 * n)
    kept = np.take(x, np.arange(cut, n - cut), axis=axis).mean(axis=axis)
    return float(kept) if np.ndim(kept) == 0 else kept


def bootstrap_ci(groups: list, stat=iqm, reps: int = BOOTSTRAP_REPS, confidence: float = CONFIDENCE,
                 seed: int = 0) -> tuple[float, float, float]:
    """(statistic, low, high): the percentile bootstrap interval of stat over seeds. With one group,
    stat(values); with two, stat(a) - stat(b), each group resampled on its own (the stratified
    bootstrap of rliable, one stratum per variant). Written here in numpy rather than taking rliable
    and its dependencies for these few lines; with 2-3 seeds an interval is wide, and honest about it.
    stat takes an axis (iqm, np.median, np.mean do): all resamples are drawn and reduced at once."""
    rng = np.random.default_rng(seed)
    groups = [np.asarray(g, float) for g in groups]

    def value(gs, axis=-1):
        return stat(gs[0], axis=axis) - stat(gs[1], axis=axis) if len(gs) == 2 else stat(gs[0], axis=axis)
    resampled = value([g[rng.integers(0, len(g), (reps, len(g)))] for g in groups])
    tail = 100 * (1 - confidence) / 2
    return float(value(groups)), float(np.percentile(resampled, tail)), float(np.percentile(resampled, 100 - tail))


def estimate(groups: list, sign: str = "") -> str:
    """bootstrap_ci as text: "0.50 [0.40, 0.60]", or the statistic alone where a group holds a single seed
    (its bootstrap is that one value: an interval would claim a certainty one run cannot give). With 2
    seeds a group's interval spans no more than their spread. sign "+" writes differences signed."""
    point, lo, hi = bootstrap_ci(groups)
    if min(len(g) for g in groups) < MIN_SEEDS_FOR_INTERVAL:
        return f"{point:{sign}.2f} (no interval from 1 seed)"
    return f"{point:{sign}.2f} [{lo:{sign}.2f}, {hi:{sign}.2f}]"


def final_success(runs: dict) -> list:
    """Each seed's final success: the mean of its last WINDOW evaluations."""
    return [float(r["test_success"][-WINDOW:].mean()) for r in runs.values()]


def intervals(variants: dict, compare: tuple | None = None) -> str:
    """Final success per variant as IQM over seeds with its bootstrap interval, and for `compare`
    (A, B) the difference A - B with its interval: "A beats B" holds where the interval is above 0."""
    pct = f"{CONFIDENCE:.0%}"
    lines = [f"| variant | seeds | final success, IQM [{pct} bootstrap CI] |", "|---|---:|---:|"]
    for name, runs in variants.items():
        lines.append(f"| {name} | {len(runs)} | {estimate([final_success(runs)])} |")
    if compare:
        a, b = compare
        difference = estimate([final_success(variants[a]), final_success(variants[b])], "+")
        lines += ["", f"{a} - {b}, final success: {difference} ({pct} stratified bootstrap "
                  f"over seeds, {BOOTSTRAP_REPS:,} resamples)"]
    return "\n".join(lines)


def steps_to(runs: dict, target: float) -> tuple[float, bool]:
    """Median over seeds of the env steps until the WINDOW-eval mean reaches target, and whether it is
    only a lower bound: a seed that never got there counts as the length of its run."""
    steps = [hit[0] if (hit := time_to_target(r, target)) else r["env_steps"][-1] for r in runs.values()]
    censored = [time_to_target(r, target) is None for r in runs.values()]
    median = float(np.median(steps))
    return median, any(c and s >= median for c, s in zip(censored, steps))


def speedup(variants: dict, fast: str, slow: str, targets=(0.5, 0.9)) -> str:
    """The paper's first claim as a table: for each target, the median env steps `fast` and `slow`
    need (">" where seeds never got there within their runs) and the ratio slow / fast."""
    lines = [f"| target | {fast}: median env steps | {slow}: median env steps | {slow} / {fast} |",
             "|---:|---:|---:|---:|"]
    for target in targets:
        (f, f_bound), (s_, s_bound) = steps_to(variants[fast], target), steps_to(variants[slow], target)
        ratio = "n/a" if f_bound else f"{'> ' if s_bound else ''}{s_ / f:.0f}x"
        lines.append(f"| {target} | {'> ' * f_bound}{f:,.0f} | {'> ' * s_bound}{s_:,.0f} | {ratio} |")
    return "\n".join(lines)


def window_mean(rows: list, column: str, steps: int, window: int = WINDOW) -> float | None:
    """Mean of `column` over the `window` evaluations ending at `steps` (rows: a progress.csv read by
    csv.DictReader); None where the run has not got there yet or did not log the column."""
    if int(rows[-1]["env_steps"]) < steps:
        return None
    upto = [r.get(column) for r in rows if int(r["env_steps"]) <= steps][-window:]
    if len(upto) < window or any(v in ("", "nan", None) for v in upto):
        return None
    return sum(float(v) for v in upto) / window


def best_window(rows, column: str) -> str:
    """The highest WINDOW-evaluation mean of `column` over the run and the env steps where it ends."""
    if any(r.get(column) in ("", "nan", None) for r in rows) or len(rows) < WINDOW:
        return "-"
    s = [float(r[column]) for r in rows]
    means = [sum(s[i - WINDOW:i]) / WINDOW for i in range(WINDOW, len(s) + 1)]
    i = max(range(len(means)), key=means.__getitem__)
    return f"{means[i]:.2f} ({int(rows[i + WINDOW - 1]['env_steps']) // 1000}k)"


def shown(x: float | None) -> str:
    """A table cell: the figure to 2 decimals, '-' where there is none (window_mean's None)."""
    return "-" if x is None else f"{x:.2f}"


def write_between_markers(path: str, marker: str, text: str):
    """Replace what stands between `<!-- marker -->` and `<!-- /marker -->` in the file at path by text
    (the tables that results scripts keep in their READMEs)."""
    with open(path) as f:
        head, rest = f.read().split(f"<!-- {marker} -->\n")
    with open(path, "w") as f:
        f.write(head + f"<!-- {marker} -->\n" + text + "\n" + rest[rest.index(f"<!-- /{marker} -->"):])


def parser():
    import argparse
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("folder", nargs="?", default="results/pick_and_place")
    p.add_argument("--only", nargs="+", default=[""], metavar="PREFIX",
                   help="only the variants whose name starts with one of these")
    p.add_argument("--leave-out", nargs="+", default=[], metavar="PREFIX",
                   help="not the variants whose name starts with one of these (after --only); "
                        "NAME- keeps NAME itself and leaves out the variants that extend it")
    p.add_argument("--smooth", type=int, default=1, metavar="N",
                   help="plot each seed's mean of N consecutive evaluations (the tables use 5)")
    p.add_argument("--name", default="", help="write <name>.png and <name>.md instead of success.png and summary.md")
    p.add_argument("--also", action="append", default=[], metavar="FOLDER/VARIANT",
                   help="add the runs of another folder's variant to the plot and table (repeatable)")
    p.add_argument("--speedup", nargs=2, metavar=("FAST", "SLOW"), help="instead, the env steps each of two "
                   "variants needs to reach 0.5 and the target, and their ratio (written to speedup.md)")
    p.add_argument("--target", type=float, default=TARGET, help="the success level of the table's first "
                   "column and the dotted line (default %(default)s)")
    p.add_argument("--compare", nargs=2, metavar=("A", "B"), help="also the difference of final success A - B "
                   "with its bootstrap interval over seeds")
    p.add_argument("--target-policy", action="store_true", help="also each variant's target-policy curves "
                   "(its seeds run with oe.py --test-target-policy), as variants of their own")
    p.add_argument("--steps", type=float, metavar="N", help="cut every curve at N env steps (compare runs "
                   "of different lengths at one budget: plot, table and final success)")
    p.add_argument("--finished", action="store_true", help="leave out the seeds still training when their "
                   "curve was committed (seed file: IN FLIGHT), whose last evaluation is no final success")
    p.add_argument("--reference", action="append", default=[], metavar="LABEL=LEVEL",
                   help="a dashed line at a success level, e.g. 'demonstrator=0.37' (repeatable)")
    return p


def outputs(args) -> list:
    """The files a command writes: <folder>/speedup.md with --speedup, else its figure and then its table."""
    if args.speedup:
        return [os.path.join(args.folder, "speedup.md")]
    png, md = (f"{args.name}.png", f"{args.name}.md") if args.name else ("success.png", "summary.md")
    return [os.path.join(args.folder, png), os.path.join(args.folder, md)]


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    if not 0 < args.target <= 1:
        print(f"error: --target is a success rate in (0, 1], got {args.target}", file=sys.stderr)
        return 2
    references = {}
    for ref in args.reference:
        label, _, level = ref.rpartition("=")
        try:
            value = float(level)
        except ValueError:
            value = None
        if not label or value is None:
            print(f"error: --reference wants LABEL=LEVEL with a number, got {ref!r}", file=sys.stderr)
            return 2
        references[label] = value
    if args.smooth < 1:
        print(f"error: --smooth is a number of evaluations >= 1, got {args.smooth}", file=sys.stderr)
        return 2
    variants = {k: v for k, v in load(args.folder).items()
                if k.startswith(tuple(args.only)) and not k.startswith(tuple(args.leave_out))}
    if args.finished:
        variants = finished(args.folder, variants)
    for extra in args.also:
        group, name = os.path.split(os.path.normpath(extra))
        runs = load(group).get(name)
        if not runs:
            print(f"error: no seed<k>.csv files in {extra}", file=sys.stderr)
            return 2
        variants[f"{name} ({os.path.basename(group)})"] = runs
    if not variants:
        print(f"error: no <variant>/seed<k>.csv files under {args.folder}", file=sys.stderr)
        return 2
    if args.steps is not None:
        if args.steps <= 0:
            print(f"error: --steps is a number of env steps > 0, got {args.steps:g}", file=sys.stderr)
            return 2
        variants = up_to(variants, args.steps)
        if any(len(r["env_steps"]) == 0 for runs in variants.values() for r in runs.values()):
            print(f"error: a run has no evaluation within {args.steps:g} env steps", file=sys.stderr)
            return 2
    if args.target_policy:
        variants = with_target_policies(variants)
    if args.speedup:
        missing = [v for v in args.speedup if v not in variants]
        if missing:
            print(f"error: no runs of {', '.join(missing)} under {args.folder}", file=sys.stderr)
            return 2
        text = speedup(variants, *args.speedup, targets=tuple(sorted({0.5, args.target})))
        with open(outputs(args)[0], "w") as f:
            f.write(text + "\n")
        print(text)
        return 0
    png, md = outputs(args)
    plot(variants, png, " ".join(args.only).strip()
         or os.path.basename(os.path.normpath(args.folder)), references, args.target, args.smooth)
    missing = [v for v in (args.compare or ()) if v not in variants]
    if missing:
        print(f"error: no runs of {', '.join(missing)} under {args.folder}", file=sys.stderr)
        return 2
    text = summary(variants, args.target) + "\n\n" + intervals(variants, args.compare)
    with open(md, "w") as f:
        f.write(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
