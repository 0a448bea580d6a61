"""Every command of the README's Quick start and Using it runs as written, in the order given, on a fresh
folder: each with a tiny budget added (one epoch of one cycle, 2 demos, 2 episodes), which changes how long it
runs, not what it means. No two of its training commands share a run folder."""
import dataclasses
import os
import re
import shlex
import shutil
import subprocess
import sys

import cli
import recipes

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRAINING_BUDGET = ["--epochs", "1", "--cycles", "1", "--optim-steps", "2", "--test-episodes", "1", "--no-progress"]
NOT_RUN = ("pip", "pytest", "tensorboard")      # the install and the suite itself; a server that never returns


def readme_commands() -> list[str]:
    readme = open(os.path.join(ROOT, "README.md")).read()
    blocks = [readme.split(f"## {section}\n")[1].split("```bash\n")[1].split("```")[0]
              for section in ("Quick start", "Using it")]
    commands = []
    for line in "".join(blocks).splitlines():
        for command in line.split("#")[0].split("&&"):
            if command.strip() and not command.strip().startswith(NOT_RUN):
                commands.append(command.strip())
    return commands


def training_config(args: list[str]) -> cli.Config | None:
    """The Config an oe.py command trains, or None for one that does not train (--play, --resume, ...)."""
    if any(a in args for a in ("--play", "--resume", "--export-policy", "--recipes")):
        return None
    _, expanded = recipes.expand(args)
    parsed = cli.build_parser().parse_args(expanded)
    given = {f.name: getattr(parsed, f.name) for f in dataclasses.fields(cli.Config) if hasattr(parsed, f.name)}
    return cli.config_from_args(given)


def with_budget(script: str, args: list[str]) -> list[str]:
    if script == "oe.py":
        cfg = training_config(args)
        if cfg is not None:
            return args + TRAINING_BUDGET + (["--n-demos", "2"] if cfg.uses_demos else [])
        if "--play" in args:
            return args + ["--test-episodes", "2"] + (["--video-episodes", "1"] if "--video" in args else [])
        return args
    if script == "demos.py":
        if "--episodes" in args:
            args = args[:args.index("--episodes") + 1] + ["2"] + args[args.index("--episodes") + 2:]
        return args + (["--episodes", "1"] if "--video" in args and "--episodes" not in args else [])
    if script == "diagnose.py":
        return args + ["--batches", "2"]
    if script == "benchmark.py":
        return args + ["--seconds", "0.05", "--optim-steps", "2"]
    return args


def test_the_readmes_training_commands_never_share_a_run_folder():
    dirs = [training_config(shlex.split(c)[2:]).run_dir for c in readme_commands()
            if c.startswith("python oe.py") and training_config(shlex.split(c)[2:]) is not None]
    assert len(dirs) >= 8 and len(set(dirs)) == len(dirs), dirs


def test_every_readme_command_runs_as_written_in_the_order_given(tmp_path):
    shutil.copytree(os.path.join(ROOT, "policies"), tmp_path / "policies")
    shutil.copytree(os.path.join(ROOT, "results", "pick_and_place"), tmp_path / "results" / "pick_and_place")
    env = {**os.environ, "MINARI_DATASETS_PATH": str(tmp_path / "minari"), "MUJOCO_GL": "egl"}
    renamed = {}                # a run folder as the README names it -> where its budgeted run is
    for command in readme_commands():
        words = shlex.split(command)
        assert words[0] == "python", command
        script, args = words[1], words[2:]
        args = [renamed.get(a, a) for a in args]
        if script == "oe.py" and training_config(args) is not None:
            renamed[training_config(args).run_dir] = training_config(with_budget(script, args)).run_dir
        out = subprocess.run([sys.executable, os.path.join(ROOT, script), *with_budget(script, args)], cwd=tmp_path,
                             env=env, capture_output=True, text=True, timeout=600)
        assert out.returncode == 0, f"{command}\n{out.stdout[-2000:]}\n{out.stderr[-2000:]}"
        assert not re.search(r"Traceback", out.stderr), command
