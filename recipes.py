"""Recipes: the configurations that the README's results rest on, each one flag away.

    python oe.py --recipes                     # each recipe, what it reached, its budget and wall time
    python oe.py --recipe stack2               # trains it (the full command is printed first)
    python oe.py --recipe stack2 --seed 4      # any flag after the recipe overrides the recipe's

A recipe is only a list of oe.py flags: `--recipe NAME ARGS` runs `oe.py FLAGS ARGS`, and argparse keeps
the last value of a flag given twice. Each recipe names the results folders whose committed seed files
measured it (tests/test_recipes.py checks that their commands are the recipe's flags, and that the
success printed here is what their curves say). A leaf module: it imports none of ours.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Recipe:
    name: str
    what: str                      # one line: the configuration and where it departs from the paper
    flags: tuple[str, ...]
    env_steps: int                 # the budget the recipe trains for
    success: str                   # the median final success of the runs that measured it
    wall_fp32: str                 # training time on one core, the other core busy with another run
    wall_bf16: str                 # the same with --precision bf16 on a CPU with native bf16, or "not measured"
    results: tuple[str, ...]       # results/FOLDER/VARIANT whose seed files measured it (same flags)


RECIPES = {r.name: r for r in (
    Recipe("pick-and-place", "the paper's method on FetchPickAndPlace, every value the paper's",
           ("--env", "FetchPickAndPlace", "--epochs", "100", "--cycles", "10", "--test-episodes", "50"),
           100_000, "0.92 fp32 / 0.94 bf16 (3 seeds each)", "42 min", "22-36 min",
           ("pick_and_place/oe", "pick_and_place_bf16/oe")),
    Recipe("stack2", "FetchStack2, the method with margin 1, actor lr 3e-4, decay 0.1, target noise 0.2 "
           "(beyond the paper)",
           ("--env", "FetchStack2", "--epochs", "100", "--cycles", "50", "--test-episodes", "50",
            "--test-target-policy", "--qfilter-margin", "1", "--lr-actor", "3e-4", "--actor-weight-decay", "0.1",
            "--target-noise", "0.2"),
           1_000_000, "0.80 actor / 0.86 target policy (3 seeds)", "3.9 h (AMD Zen 3) to 7.5 h (Intel Xeon)", "81-95 min (AMD Zen 5)",
           ("stack2_confirm/margin1-lra3e-4-wd0.1-tnoise0.2",)),
    Recipe("stack3", "FetchStack3 with the step reward, the method with margin 1, actor lr 1e-4, decay 0.3, "
           "target noise 0.2, goal-relative inputs, the demos' normaliser (beyond the paper)",
           ("--env", "FetchStack3", "--reward", "step", "--epochs", "134", "--cycles", "50", "--test-episodes", "50",
            "--test-target-policy", "--qfilter-margin", "1", "--lr-actor", "1e-4", "--actor-weight-decay", "0.3",
            "--target-noise", "0.2", "--goal-relative", "--norm-demos-only"),
           2_010_000, "0.61 actor / 0.69 target policy (2 seeds)", "4.8 h (AMD Zen 3 and Zen 5)", "3.2 h (AMD Zen 5)",
           ("stack3/margin1-lra1e-4-wd0.3-tnoise0.2-goalrel-normdemos",)),
    Recipe("bitflip", "the HER paper's bit-flipping toy, n = 15: DQN + HER with the final strategy",
           ("--env", "BitFlip", "--n-bits", "15", "--hidden", "256", "--layers", "1", "--epochs", "15",
            "--cycles", "50", "--test-episodes", "20", "--her-strategy", "final"),
           22_500, "1.00 (3 seeds)", "1 min", "1 min (AMD Zen 5)", ("bitflip_fig1/n15-final",)),
)}


def expand(argv: list[str]) -> tuple[Recipe | None, list[str]]:
    """argv with `--recipe NAME` (or `--recipe=NAME`) replaced by the recipe's flags, less those that argv
    gives itself (which override them: the expanded command is the one that runs). Raises ValueError (a
    one-line message) for an unknown name."""
    for i, arg in enumerate(argv):
        if arg == "--recipe" or arg.startswith("--recipe="):
            name = arg.split("=", 1)[1] if "=" in arg else (argv[i + 1] if i + 1 < len(argv) else "")
            rest = argv[:i] + argv[i + (1 if "=" in arg else 2):]
            if name not in RECIPES:
                raise ValueError(f"--recipe {name or '(none given)'} is not a recipe; the recipes: "
                                 f"{', '.join(RECIPES)} (python oe.py --recipes)")
            if any(a == "--recipe" or a.startswith("--recipe=") for a in rest):
                raise ValueError("--recipe is given twice; give one recipe and override its flags after it")
            given = {flag_name(group[0]) for group in flag_groups(rest)}
            kept = [a for group in flag_groups(list(RECIPES[name].flags)) if flag_name(group[0]) not in given
                    for a in group]
            return RECIPES[name], kept + rest
    return None, list(argv)


def flag_groups(argv: list[str]) -> list[list[str]]:
    """argv cut into flags, each with the values that follow it ("--seed 4" is one group)."""
    groups = []
    for arg in argv:
        if arg.startswith("--") or not groups:
            groups.append([arg])
        else:
            groups[-1].append(arg)
    return groups


def flag_name(flag: str) -> str:
    """The setting a flag sets: --no-resets and --resets set the same one, --seed=4 and --seed too."""
    name = flag.split("=", 1)[0].removeprefix("--")
    return name.removeprefix("no-")


def listing() -> str:
    """`python oe.py --recipes`: one block per recipe."""
    lines = []
    for r in RECIPES.values():
        lines += [f"{r.name}: {r.what}",
                  f"    python oe.py {' '.join(r.flags)}",
                  f"    {r.env_steps:,} env steps; success {r.success}; one core: {r.wall_fp32} fp32, "
                  f"{r.wall_bf16} bf16; measured in results/{', results/'.join(r.results)}", ""]
    return "\n".join(lines).rstrip()


def table() -> str:
    """The README's recipes table (tests/test_readme.py checks that it is this)."""
    rows = ["| recipe | what it trains | env steps | success | one core: fp32 / bf16 | measured in |",
            "|---|---|---:|---|---|---|"]
    rows += [f"| `{r.name}` | {r.what} | {r.env_steps:,} | {r.success} | {r.wall_fp32} / {r.wall_bf16} | "
             + ", ".join(f"[{v}](results/{v.split('/')[0]}/)" for v in r.results) + " |"
             for r in RECIPES.values()]
    return "\n".join(rows)
