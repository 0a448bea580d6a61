"""Every arm the FetchStack campaign has run, failures too, in one table per results folder
(results/stack_search/README.md, between the campaign-arms markers): per variant and seed, the flags that set it
apart from the folder's other runs (read from its seed file's command, so nothing is transcribed by hand), the env
steps it reached, the mean test success of its last 5 evaluations and its best 5-evaluation mean (with where it
ends), of the actor and of the target policy where the run tested it, the commit, and whether the run is still in
flight or was lost unfinished. The plays of 200 test episodes and what each arm showed are in each folder's README.

    python results/stack_search/arms.py [--write]
"""
import csv
import glob
import os
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.dirname(HERE)
sys.path.insert(0, os.path.dirname(RESULTS))
import plot_results  # noqa: E402  (the repository's results tables)

FOLDERS = {  # the campaign's results folders, in the order of its stages
    "stack_search": "stage 1, the screen (FetchStack2, clean demos)",
    "stack2_confirm": "stage 2, the confirmation to 1M (FetchStack2, clean demos)",
    "stack3": "stage 3, three blocks (FetchStack3)",
    "stack2_imperfect_moderate": "claim 3, first design (a noisy, detouring demonstrator that gives up; 0.54)",
    "stack2_giveups": "claim 3, second design (a clean demonstrator that gives up; 0.61)",
}
NOT_FLAGS = ("--seed", "--no-progress")   # the same for every run: a seed is its own column


def flag_groups(command: str) -> list[str]:
    """A seed file's oe.py command as its flags, each with its values ('--lr-actor 3e-4'), paths to the
    demo files shortened to demos/NAME (where `python demos.py ... --out demos/NAME` makes them on any machine)."""
    tokens = command.split()
    groups = []
    for token in tokens[tokens.index("oe.py") + 1:] if "oe.py" in tokens else []:   # past the launcher
        if token.endswith(".npz") and "/" in token:
            token = "demos/" + os.path.basename(token)
        if token.startswith("--") or not groups:
            groups.append(token)
        else:
            groups[-1] += " " + token
    return [g for g in groups if g.split()[0] not in NOT_FLAGS]


def seed_file(path: str) -> dict:
    """The fields of results/run.sh's seed file (command, commit, wall, ...); repeated ones keep the last."""
    with open(path) as f:
        return {k.strip(): v.strip() for k, _, v in (line.partition(":") for line in f) if v}


def run_status(wall: str) -> str:
    """What a seed file's wall line says of its run: '' finished, 'in flight', or 'lost' (its checkpoint went
    with a machine before it finished: the curve stops there until it is trained again)."""
    if "IN FLIGHT when lost" in wall:
        return "lost"
    return "in flight" if "IN FLIGHT" in wall else ""


def runs_of(folder: str) -> list[tuple[str, str, dict, list]]:
    """(variant, seed, seed file, curve rows) of every committed curve in a results folder."""
    out = []
    for csv_path in sorted(glob.glob(os.path.join(RESULTS, folder, "*", "seed*.csv"))):
        variant, seed = os.path.basename(os.path.dirname(csv_path)), os.path.basename(csv_path)[4:-4]
        info_path = csv_path[:-4] + ".txt"
        info = seed_file(info_path) if os.path.exists(info_path) else {}
        with open(csv_path) as f:
            rows = list(csv.DictReader(f))
        if rows:
            out.append((variant, seed, info, rows))
    return out


def folder_table(folder: str) -> str:
    runs = runs_of(folder)
    commands = [flag_groups(info["command"]) for _, _, info, _ in runs if "command" in info]
    common = [g for g in commands[0] if all(g in c for c in commands)] if commands else []
    lines = [f"**`{folder}`**: {FOLDERS[folder]}; every run `{' '.join(common)}` plus its flags "
             f"([README]({os.path.relpath(os.path.join(RESULTS, folder), HERE)}/README.md)).", "",
             "| variant | its flags | seed | env steps | last 5 evals: actor / target | best 5: actor | "
             "best 5: target | commit | |",
             "|---|---|---:|---:|---:|---:|---:|---|---|"]
    for variant, seed, info, rows in runs:
        flags = " ".join(g for g in flag_groups(info.get("command", "")) if g not in common) or "-"
        steps = int(rows[-1]["env_steps"])
        last = " / ".join(plot_results.shown(plot_results.window_mean(rows, column, steps))
                          for column in ("test_success", "test_success_target"))
        status = run_status(info.get("wall", ""))
        best_actor, best_target = (plot_results.best_window(rows, c) for c in ("test_success", "test_success_target"))
        lines.append(f"| `{variant}` | `{flags}` | {seed} | {steps:,} | {last} | {best_actor} | {best_target} | "
                     f"{info.get('commit', '-')} | {status} |")
    return "\n".join(lines)


def table() -> str:
    return "\n\n".join(folder_table(folder) for folder in FOLDERS)


if __name__ == "__main__":
    text = table()
    if "--write" in sys.argv:
        plot_results.write_between_markers(os.path.join(HERE, "README.md"), "campaign-arms", text)
    print(text)
