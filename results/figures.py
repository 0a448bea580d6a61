"""Every figure and summary table under results/ that plot_results.py makes, with the command that makes it.

    python results/figures.py            # redraws them all from the committed curves
    python results/figures.py --check    # names those that the committed curves no longer give (exit 1 if any)

A figure's command is also written beside it in its folder's README; this list is the one a test
(tests/test_figures.py) replays in a copy of results/, so that a committed table can only be what its
committed curves give: a variant that a prefix of --only comes to match, or a curve extended after its
figure was drawn, shows up there instead of passing unseen. Commands that draw a whole folder of the
stacking campaign take --finished, so that a curve committed while its run is in flight changes nothing.
(results/bitflip_fig1/figure.py and results/claims.py make their own tables.)
"""
import contextlib
import filecmp
import io
import os
import shlex
import shutil
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import plot_results  # noqa: E402
from claims import STACK3, STACK3_LR1E4  # noqa: E402  (stage 3's two configurations, named once)

STACK3_LR3E4, STACK3_LR1E4 = os.path.basename(STACK3), os.path.basename(STACK3_LR1E4)   # variants within results/stack3

# plot_results.py's arguments, one figure each, paths relative to the repository's root
FIGURES = [
    "results/pick_and_place",
    "results/pick_and_place --speedup oe her",
    "results/pick_and_place_bf16 --also results/pick_and_place/oe --compare oe 'oe (pick_and_place)'",
    "results/imperfect --reference 'demonstrator (0.37 of its demos)=0.37'",
    "results/scale --also results/pick_and_place/oe",
    "results/her --only bitflip10 --name bitflip10",
    "results/her --only bitflip15 --name bitflip15",
    "results/her --only fetch --name fetch",
    "results/stack2 --target 0.8",
    "results/stack2 --target 0.1 --speedup oe her",
    "results/stack2_step --also results/stack2/oe --target 0.2",
    "results/stack2_imperfect --target 0.5 --reference 'demonstrator (0.49 of its demos)=0.49'",
    "results/stack_search --target 0.8 --smooth 5 --finished",
    "results/stack2_confirm --target 0.8 --target-policy --smooth 5 --finished",
    "results/stack2_confirm --only margin1-lra3e-4-wd0.1 bc-only-lra3e-4-wd0.1 --leave-out margin1-lra3e-4-wd0.1-"
    " --target 0.8 --target-policy --smooth 5 --name decay",
    "results/stack3 --target 0.1 --only oe her bc-only --leave-out bc-only-lra3e-4-wd0.1- bc-only-lra3e-4-wd0.3",
    "results/stack3 --only bc-only-lra3e-4-wd0.1 margin1-lra3e-4-wd0.1-tnoise0.2 --leave-out"
    " bc-only-lra3e-4-wd0.1-goalrel bc-only-lra3e-4-wd0.1-perturb0.1 margin1-lra3e-4-wd0.1-tnoise0.2-"
    " --target 0.5 --target-policy --smooth 5 --name cloning",
    f"results/stack3 --name stage3 --only {STACK3_LR3E4} her oe --leave-out {STACK3_LR3E4}-"
    " --target-policy --target 0.5 --smooth 5",
    f"results/stack3 --name fig5 --only {STACK3_LR3E4} no-bc-lra3e-4-wd0.3 --leave-out {STACK3_LR3E4}-future"
    f" {STACK3_LR3E4}-polyak {STACK3_LR3E4}-optim80 {STACK3_LR3E4}-lrc3e-4"
    " --steps 750000 --target-policy --smooth 5 --target 0.5",
    f"results/stack3 --name screens --only {STACK3_LR3E4} margin1-lra1e-4 margin1-lra3e-4-wd1"
    f" --leave-out {STACK3_LR3E4}-no-resets --steps 750000 --target-policy --smooth 5 --target 0.5",
    f"results/stack3 --name must_show --only {STACK3_LR1E4} {STACK3_LR3E4}"
    f" her oe --leave-out {STACK3_LR3E4}- --target-policy --target 0.5 --smooth 5",
]


def outputs(figure: str) -> list:
    """The files a figure's command writes, relative to the repository's root (plot_results.outputs)."""
    return plot_results.outputs(plot_results.parser().parse_args(shlex.split(figure)))


def draw(root: str, figures=FIGURES) -> None:
    """Runs every command with root as the working directory (plot_results writes into the folders)."""
    here = os.getcwd()
    os.chdir(root)
    try:
        for figure in figures:
            with contextlib.redirect_stdout(io.StringIO()):
                status = plot_results.main(shlex.split(figure))
            if status != 0:
                raise SystemExit(f"error: plot_results.py {figure} exited with {status}")
    finally:
        os.chdir(here)


def changed(figures=FIGURES, tables_only: bool = False) -> list:
    """The outputs that the commands make differently from the committed ones, drawn in a copy of results/."""
    with tempfile.TemporaryDirectory() as copy:
        shutil.copytree(os.path.join(ROOT, "results"), os.path.join(copy, "results"))
        draw(copy, figures)
        made = [path for figure in figures for path in outputs(figure)
                if not (tables_only and path.endswith(".png"))]
        return [path for path in made if not os.path.exists(os.path.join(ROOT, path))
                or not filecmp.cmp(os.path.join(ROOT, path), os.path.join(copy, path), shallow=False)]


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv == ["--check"]:
        stale = changed()
        for path in stale:
            print(f"{path}: not what its command makes from the committed curves")
        return 1 if stale else 0
    if argv:
        print("usage: python results/figures.py [--check]", file=sys.stderr)
        return 2
    draw(ROOT)
    return 0


if __name__ == "__main__":
    sys.exit(main())
