"""The README's results table, from the committed curves: each of the paper's claims as a difference of
final success (the mean of a run's last 5 evaluations) between two variants, with the interquartile
mean over seeds and its 95% stratified bootstrap interval (plot_results.bootstrap_ci).

    python results/claims.py --summary  # the README's claims table: each claim, the paper's form and beyond
    python results/claims.py            # every comparison measured: the table of results/README.md

"A beats B" holds where the interval lies above 0. With 2-3 seeds an interval is wide, and says so; with
2 seeds a side it can be no wider than those seeds' spread, and a row with 1 seed on a side prints the
difference alone (plot_results.estimate).
Only finished runs count (a seed file that says IN FLIGHT leaves its seed out); a variant named with the
suffix " (target policy)" is compared by its target (Polyak-averaged) actor's curves. A row may end with
a budget in env steps: every curve is then cut there (plot_results.up_to), so that runs of different lengths
compare at one budget, and a seed still in flight counts once its curve has reached the budget.
"""
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import plot_results  # noqa: E402

TARGET_POLICY = " (target policy)"  # a spec ending so reads the target (Polyak-averaged) actor's curves

STACK3 = "stack3/margin1-lra3e-4-wd0.3-tnoise0.2-goalrel-normdemos"   # the stack3 configuration at the actor's lr 3e-4
STACK3_LR1E4 = "stack3/margin1-lra1e-4-wd0.3-tnoise0.2-goalrel-normdemos"   # the same, the actor's lr 1e-4: to 2M

# (claim, task, folder A/variant, folder B/variant or a fixed level with its label, the detail's link[, budget])
ROWS = [
    ("1. speed-up over RL", "FetchPickAndPlace, 100k steps", "pick_and_place/oe", "pick_and_place/her",
     "results/README.md#pick-and-place"),
    ("1. speed-up over RL", "FetchStack2, 500k steps", "stack2/oe", "stack2/her", "results/README.md#stacking"),
    ("1. speed-up over RL", "FetchStack3 (step reward), 750k steps, margin 1 + lr 3e-4 + decay 0.3 + target noise + "
     "goal-relative inputs + the demos' normaliser (beyond the paper), its target policy against HER alone's actor",
     STACK3 + TARGET_POLICY, "stack3/her", "results/stack3/README.md", 750_000),
    ("1. speed-up over RL", "FetchStack3 (step reward), 2.01M steps, the same with the actor's lr 1e-4 (beyond the "
     "paper), its target policy against HER alone's actor (seeds to 750k and to 2.01M)",
     STACK3_LR1E4 + TARGET_POLICY, "stack3/her", "results/stack3/README.md", 2_010_000),
    ("2. beats BC alone", "FetchPickAndPlace, perfect demos", "pick_and_place/oe", "pick_and_place/bc-only",
     "results/README.md#pick-and-place"),
    ("2. beats BC alone", "FetchPickAndPlace, imperfect demos", "imperfect/oe", "imperfect/bc-only",
     "results/README.md#imperfect-demonstrations"),
    ("2. beats BC alone", "FetchStack2, perfect demos", "stack2/oe", "stack2/bc-only", "results/README.md#stacking"),
    ("2. beats BC alone", "FetchStack2, perfect demos, 1M steps, margin 1 + lr 3e-4 + decay (beyond the paper)",
     "stack2_confirm/margin1-lra3e-4-wd0.1", "stack2_confirm/bc-only-lra3e-4-wd0.1", "results/stack2_confirm/README.md"),
    ("2. beats BC alone", "FetchStack2, the same, target policies",
     "stack2_confirm/margin1-lra3e-4-wd0.1" + TARGET_POLICY, "stack2_confirm/bc-only-lra3e-4-wd0.1" + TARGET_POLICY,
     "results/stack2_confirm/README.md"),
    ("2. beats BC alone", "FetchStack2, perfect demos, 1M steps, the same + target noise 0.2 (beyond the paper)",
     "stack2_confirm/margin1-lra3e-4-wd0.1-tnoise0.2", "stack2_confirm/bc-only-lra3e-4-wd0.1",
     "results/stack2_confirm/README.md"),
    ("2. beats BC alone", "FetchStack2, the same + target noise, target policies",
     "stack2_confirm/margin1-lra3e-4-wd0.1-tnoise0.2" + TARGET_POLICY,
     "stack2_confirm/bc-only-lra3e-4-wd0.1" + TARGET_POLICY, "results/stack2_confirm/README.md"),
    ("beyond the paper vs the paper's form", "FetchStack2, perfect demos, 1M steps, margin 1 + lr 3e-4 + decay + target "
     "noise 0.2 against the paper's form (defaults, fp32)", "stack2_confirm/margin1-lra3e-4-wd0.1-tnoise0.2",
     "stack2_confirm/oe", "results/stack2_confirm/README.md", 1_000_000),
    ("2. beats BC alone", "FetchStack3 (step reward), 750k steps, the stack3 configuration at lr 3e-4 (beyond the paper) against "
     "BC alone with the same decay and goal-relative inputs, target policies", STACK3 + TARGET_POLICY,
     "stack3/bc-only-lra3e-4-wd0.3-goalrel" + TARGET_POLICY, "results/stack3/README.md", 750_000),
    ("3. beats the demonstrator", "FetchPickAndPlace, imperfect demos", "imperfect/oe", ("demonstrator", 0.44),
     "results/README.md#imperfect-demonstrations"),
    ("3. (the Q-filter's part)", "FetchPickAndPlace, imperfect demos", "imperfect/no-qfilter", ("demonstrator", 0.44),
     "results/README.md#imperfect-demonstrations"),
    ("3. beats the demonstrator", "FetchStack2, imperfect demos", "stack2_imperfect/oe", ("demonstrator", 0.49),
     "results/README.md#stacking-from-imperfect-demos"),
    ("3. beats the demonstrator", "FetchStack2, give-up demos, 300k, the paper's form", "stack2_giveups/oe",
     ("demonstrator", 0.61), "results/stack2_giveups/README.md"),
    ("3. beats the demonstrator", "FetchStack2, give-up demos, 300k, margin 1 + lr 3e-4 + decay 0.3 + target noise + "
     "goal-relative inputs + demo hindsight (beyond the paper; the best measured there), target policy",
     "stack2_giveups/margin1-lra3e-4-wd0.3-tnoise0.2-goalrel-demohindsight" + TARGET_POLICY, ("demonstrator", 0.61),
     "results/stack2_giveups/README.md"),
    ("3. (the Q-filter's part)", "FetchStack2, give-up demos, 300k, the same with the paper's filter (no margin), "
     "target policy", "stack2_giveups/lra3e-4-wd0.3-tnoise0.2-goalrel-demohindsight" + TARGET_POLICY,
     ("demonstrator", 0.61), "results/stack2_giveups/README.md"),
    ("3. (the Q-filter's part)", "FetchStack2, give-up demos, 300k, the same without the filter, target policy",
     "stack2_giveups/no-qfilter-lra3e-4-wd0.3-tnoise0.2-goalrel-demohindsight" + TARGET_POLICY, ("demonstrator", 0.61),
     "results/stack2_giveups/README.md"),
    ("Q-filter ablation", "FetchPickAndPlace, imperfect demos", "imperfect/oe", "imperfect/no-qfilter",
     "results/README.md#imperfect-demonstrations"),
    ("Q-filter ablation", "FetchStack2, perfect demos", "stack2/oe", "stack2/no-qfilter", "results/README.md#stacking"),
    ("Q-filter ablation", "FetchStack2, perfect demos, 1M steps, margin 1 + lr 3e-4 + decay + target noise 0.2 "
     "(beyond the paper) against the same without the filter", "stack2_confirm/margin1-lra3e-4-wd0.1-tnoise0.2",
     "stack2_confirm/no-qfilter-lra3e-4-wd0.1-tnoise0.2", "results/stack2_confirm/README.md", 1_000_000),
    ("Q-filter ablation", "FetchStack2, the same, target policies",
     "stack2_confirm/margin1-lra3e-4-wd0.1-tnoise0.2" + TARGET_POLICY,
     "stack2_confirm/no-qfilter-lra3e-4-wd0.1-tnoise0.2" + TARGET_POLICY, "results/stack2_confirm/README.md",
     1_000_000),
    ("BC ablation (Fig. 5)", "FetchStack3 (step reward), 750k steps, the same without the BC loss, target policies",
     STACK3 + TARGET_POLICY, "stack3/no-bc-lra3e-4-wd0.3-tnoise0.2-goalrel-normdemos" + TARGET_POLICY,
     "results/stack3/README.md", 750_000),
    ("resets ablation (Fig. 5)", "FetchStack3 (step reward), 750k steps, the same without resets to demo states, "
     "target policies", STACK3 + TARGET_POLICY, "stack3/margin1-lra3e-4-wd0.3-tnoise0.2-goalrel-normdemos-no-resets"
     + TARGET_POLICY, "results/stack3/README.md", 750_000),
    ("HER paper, Fig. 1", "bit-flipping, n = 20, DQN", "bitflip_fig1/n20-final", "bitflip_fig1/n20-no-her",
     "results/bitflip_fig1/summary.md"),
    ("HER paper, Fig. 1", "bit-flipping, n = 40, DQN", "bitflip_fig1/n40-final", "bitflip_fig1/n40-no-her",
     "results/bitflip_fig1/summary.md"),
    ("bf16 learns as fp32", "FetchPickAndPlace, 100k steps", "pick_and_place_bf16/oe", "pick_and_place/oe",
     "results/pick_and_place_bf16/README.md"),
]


SPEED_TARGET = 0.5

STACK2 = "stack2_confirm/margin1-lra3e-4-wd0.1-tnoise0.2"          # the stack2 recipe
SAME = "same"      # a claims cell whose recipe is the paper's form itself

# The README's claims table: each of the paper's claims on one task, the paper's form beside the recipe's
# (or the best configuration measured beyond the paper, named in the task), each cell one comparison:
# (A, B[, budget]) with B a variant or a (label, level) to beat; None where it was not run.
# (claim, task, the paper's form, beyond the paper, the detail's link)
SUMMARY = [
    ("1. faster than RL alone (A − HER)", "FetchPickAndPlace, 100k steps", ("pick_and_place/oe", "pick_and_place/her"),
     SAME, "results/pick_and_place/README.md"),
    ("1. faster than RL alone (A − HER)", "FetchStack2, 500k steps; recipe stack2's target policy",
     ("stack2/oe", "stack2/her"), (STACK2 + TARGET_POLICY, "stack2/her", 500_000), "results/stack2_confirm/README.md"),
    ("1. faster than RL alone (A − HER)", "FetchStack3, step reward; the paper's form at 750k, recipe stack3's target "
     "policy at 2.01M", ("stack3/oe", "stack3/her", 750_000), (STACK3_LR1E4 + TARGET_POLICY, "stack3/her", 2_010_000),
     "results/stack3/README.md"),
    ("2. beats BC alone (A − BC)", "FetchPickAndPlace, imperfect demos", ("imperfect/oe", "imperfect/bc-only"), SAME,
     "results/imperfect/README.md"),
    ("2. beats BC alone (A − BC)", "FetchStack2; the paper's form at 500k, recipe stack2 at 1M against BC with its decay, target policies",
     ("stack2/oe", "stack2/bc-only"), (STACK2 + TARGET_POLICY, "stack2_confirm/bc-only-lra3e-4-wd0.1" + TARGET_POLICY),
     "results/stack2_confirm/README.md"),
    ("3. beats its demonstrator (A vs it)", "FetchPickAndPlace, imperfect demos", ("imperfect/oe", ("it", 0.44)), SAME,
     "results/imperfect/README.md"),
    ("3. beats its demonstrator (A vs it)", "FetchStack2, a demonstrator that gives up in 40%, 300k; beyond: the best "
     "measured there (goal-relative, demo hindsight), target policy", ("stack2_giveups/oe", ("it", 0.61)),
     ("stack2_giveups/margin1-lra3e-4-wd0.3-tnoise0.2-goalrel-demohindsight" + TARGET_POLICY, ("it", 0.61)),
     "results/stack2_giveups/README.md"),
    ("Q-filter (A − without it)", "FetchPickAndPlace, imperfect demos", ("imperfect/oe", "imperfect/no-qfilter"), SAME,
     "results/imperfect/README.md"),
    ("Q-filter (A − without it)", "FetchStack2; recipe stack2 at 1M, target policies", ("stack2/oe", "stack2/no-qfilter"),
     (STACK2 + TARGET_POLICY, "stack2_confirm/no-qfilter-lra3e-4-wd0.1-tnoise0.2" + TARGET_POLICY, 1_000_000),
     "results/stack2_confirm/README.md"),
    ("Fig. 5: BC loss (A − without it)", "FetchStack3, step reward, 750k; the stack3 configuration at lr 3e-4, target policies",
     None, (STACK3 + TARGET_POLICY, "stack3/no-bc-lra3e-4-wd0.3-tnoise0.2-goalrel-normdemos" + TARGET_POLICY, 750_000),
     "results/stack3/README.md"),
    ("Fig. 5: resets (A − without them)", "FetchStack3, the same", None,
     (STACK3 + TARGET_POLICY, "stack3/margin1-lra3e-4-wd0.3-tnoise0.2-goalrel-normdemos-no-resets" + TARGET_POLICY,
      750_000), "results/stack3/README.md"),
]


def cell(comparison) -> str:
    """One comparison of the claims table as its cell: the difference with its interval and the seeds, or
    the success against the level to beat."""
    if comparison is None:
        return "not run"
    if comparison == SAME:
        return "= the paper's form"
    a, b, budget = (*comparison, None)[:3]
    fa = plot_results.final_success(runs(a, budget))
    if isinstance(b, tuple):
        return f"{plot_results.estimate([fa])} vs {b[1]:.2f} ({len(fa)} seeds)"
    fb = plot_results.final_success(runs(b, budget))
    one = " (no interval from 1 seed)"
    estimate = plot_results.estimate([fa, fb], "+")
    return estimate.removesuffix(one) + f" ({len(fa)} v {len(fb)} seeds{', no interval' if one in estimate else ''})"


def summary() -> str:
    """The README's claims table (SUMMARY); the full one, every comparison measured, is table()."""
    lines = ["| the paper's claim | task | the paper's form | beyond the paper | |", "|---|---|---:|---:|---|"]
    return "\n".join(lines + [f"| {claim} | {task} | {cell(paper)} | {cell(beyond)} | [details]({link}) |"
                              for claim, task, paper, beyond, link in SUMMARY])


def runs(spec: str, budget: int | None = None) -> dict:
    """The finished seeds of "folder/variant" (a claim compares final success; runs in flight are left out,
    unless they have reached the budget), each cut at the budget when there is one."""
    folder, variant = spec.removesuffix(TARGET_POLICY).split("/")
    path = os.path.join(HERE, folder)
    seeds = {seed: r for seed, r in plot_results.load(path)[variant].items()
             if not plot_results.in_flight(path, variant, seed)
             or (budget is not None and r["env_steps"][-1] >= budget)}
    if budget is not None:
        seeds = plot_results.up_to({variant: seeds}, budget)[variant]
    if spec.endswith(TARGET_POLICY):
        return plot_results.with_target_policies({variant: seeds})[variant + plot_results.TARGET_POLICY_SUFFIX]
    return seeds


def ratio(x: float) -> str:
    """A speed-up as the table prints it: one decimal below 10x (a 1.3x is not a 1x), whole numbers above."""
    return f"{x:.1f}" if x < 10 else f"{x:.0f}"


def row(claim, task, a, b, link, budget=None) -> str:
    fa = plot_results.final_success(runs(a, budget))
    if isinstance(b, tuple):
        label, level = b
        return (f"| {claim} | {task} | `{a}` ({len(fa)} seed{'s' * (len(fa) != 1)}) vs the {label} ({level:.2f}) | "
                f"{plot_results.estimate([fa])} vs {level:.2f} | [details]({link}) |")
    fb = plot_results.final_success(runs(b, budget))
    speed = ""
    if claim.startswith("1."):      # the claim is about speed: the median env steps to a 0.5 success (5-eval mean)
        (sa, a_bound), (sb, b_bound) = (plot_results.steps_to(runs(v, budget), SPEED_TARGET) for v in (a, b))
        speed = (f"; env steps to {SPEED_TARGET}: {'> ' * a_bound}{sa / 1000:.0f}k vs {'> ' * b_bound}{sb / 1000:.0f}k"
                 + ("" if a_bound else f" ({'> ' * b_bound}{ratio(sb / sa)}x)"))
    return (f"| {claim} | {task} | `{a}` − `{b}` ({len(fa)} vs {len(fb)} seeds) | "
            f"{plot_results.estimate([fa, fb], '+')}{speed} | [details]({link}) |")


def table() -> str:
    """Every comparison (ROWS), as results/README.md holds it: its links are relative to results/."""
    lines = ["| claim | task | comparison | final success, IQM difference [95% CI] | |", "|---|---|---|---:|---|"]
    return "\n".join(lines + [row(*r[:4], r[4].removeprefix("results/"), *r[5:]) for r in ROWS])


if __name__ == "__main__":
    print(summary() if sys.argv[1:] == ["--summary"] else table())
