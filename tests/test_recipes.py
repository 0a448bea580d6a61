"""Recipes: each is the configuration that its results folders measured, its success is what their
committed curves say, and `--recipe NAME` trains it with every flag after it overriding it."""
import dataclasses
import os
import shlex
import sys

import numpy as np
import pytest

import cli
import recipes

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "results"))
import claims  # noqa: E402
import plot_results  # noqa: E402

# what may differ between a recipe and a run that measured it: the seed, the machine's settings, the run dir
NOT_THE_RECIPE = {"seed", "precision", "progress", "run_dir", "torch_threads", "device"}


def config_of(argv: list[str]) -> dict:
    args = cli.build_parser().parse_args(argv)
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(cli.Config) if hasattr(args, f.name)}
    cfg = dataclasses.asdict(cli.config_from_args(given))
    return {k: v for k, v in cfg.items() if k not in NOT_THE_RECIPE}


def seed_file_commands(variant: str) -> list[list[str]]:
    folder = os.path.join(ROOT, "results", variant)
    commands = []
    for name in sorted(os.listdir(folder)):
        if name.startswith("seed") and name.endswith(".txt"):
            line = next(li for li in open(os.path.join(folder, name)) if li.startswith("command:"))
            words = shlex.split(line.removeprefix("command:"))
            commands.append(words[words.index("oe.py") + 1:])
    return commands


@pytest.mark.parametrize("name", list(recipes.RECIPES))
def test_a_recipe_is_the_configuration_of_the_seed_files_that_measured_it(name):
    recipe = recipes.RECIPES[name]
    commands = [c for variant in recipe.results for c in seed_file_commands(variant)]
    assert commands, f"no seed file records how {name} was measured"
    for command in commands:
        assert config_of(command) == config_of(list(recipe.flags)), shlex.join(command)


@pytest.mark.parametrize("name", list(recipes.RECIPES))
def test_a_recipes_success_is_the_median_final_success_of_its_committed_curves(name):
    recipe = recipes.RECIPES[name]
    for variant in recipe.results:
        seeds = claims.runs(variant)
        assert all(r["env_steps"][-1] == recipe.env_steps for r in seeds.values())
        actor = np.median(plot_results.final_success(seeds))
        assert f"{actor:.2f}" in recipe.success, variant
        if recipe.flags.count("--test-target-policy"):
            target = np.median(plot_results.final_success(claims.runs(variant + claims.TARGET_POLICY)))
            assert f"{target:.2f} target policy" in recipe.success, variant
        assert f"({len(seeds)} seeds" in recipe.success, variant


def started(monkeypatch, argv, capsys):
    """The Config that `oe.py argv` would train, and what it printed first (training replaced by a stub)."""
    trained = {}
    monkeypatch.setattr(cli, "train", lambda cfg, resume=None: trained.setdefault("cfg", cfg))
    monkeypatch.setattr(cli.demos, "ensure_cached", lambda cfg: None)
    assert cli.main(argv) == 0
    return trained["cfg"], capsys.readouterr().out.splitlines()[0]


def test_recipe_stack2_prints_its_expanded_command_and_trains_it(monkeypatch, capsys, tmp_path):
    cfg, first = started(monkeypatch, ["--recipe", "stack2", "--epochs", "1", "--cycles", "2", "--test-episodes", "2",
                                       "--run-dir", str(tmp_path / "run")], capsys)
    assert first.startswith("recipe stack2: python oe.py --env FetchStack2 ")
    assert (cfg.env, cfg.qfilter_margin, cfg.lr_actor, cfg.actor_weight_decay, cfg.target_noise) == \
        ("FetchStack2", 1, 3e-4, 0.1, 0.2)
    assert (cfg.epochs, cfg.cycles, cfg.test_episodes) == (1, 2, 2)      # the flags after it override it
    assert first.count("--epochs") == 1 and "--epochs 1" in first        # and the printed command is what runs


def test_every_flag_after_a_recipe_overrides_it(monkeypatch, capsys, tmp_path):
    cfg, _ = started(monkeypatch, ["--recipe", "stack2", "--seed", "4", "--no-test-target-policy",
                                   "--run-dir", str(tmp_path / "run")], capsys)
    assert (cfg.seed, cfg.test_target_policy, cfg.lr_actor) == (4, False, 3e-4)


def test_recipes_lists_each_recipe_with_its_success_budget_wall_time_and_folder(capsys):
    assert cli.main(["--recipes"]) == 0
    out = capsys.readouterr().out
    for r in recipes.RECIPES.values():
        assert f"{r.name}: " in out and r.success in out and f"{r.env_steps:,} env steps" in out
        assert r.wall_fp32 in out and f"results/{r.results[0]}" in out


@pytest.mark.parametrize("argv, says", [(["--recipe", "stack9"], "is not a recipe; the recipes: pick-and-place"),
                                        (["--recipe"], "is not a recipe"),
                                        (["--recipe", "stack2", "--recipe", "stack3"], "given twice"),
                                        (["--recipe", "stack2", "--play", "runs/x"], "starts a training run")])
def test_a_bad_recipe_is_one_line(argv, says, capsys):
    assert cli.cli(argv=argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err
