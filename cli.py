"""The command line of oe.py: flags (one per Config field), their checks, --resume and --play.

`python oe.py ...` runs `main` here; demos.py and benchmark.py report their bad input through `cli`
too. Kept beside oe.py so that oe.py holds the algorithm and its training loop.
"""
from __future__ import annotations

import argparse
import dataclasses
import math
import os
import re
import sys

import numpy as np
import torch

import demos
import recipes
from demo_file import DemoFileError
from distributed import barrier, init_from_environment, world
from errors import OneLineParser, TrainingFault, UsageError, one_line
from hardware import native_bf16_matmuls
from runlog import (CHECKPOINT, NORMALISERS, check_writable, is_policy, load_checkpoint, policy_state, success_text,
                    summarise_episodes, write_atomically)
from envs import env_id, make_env
from oe import Config, Run, agent_class, rollout, train


RESUME_MAY_CHANGE = ("epochs", "progress", "torch_threads", "device")   # a checkpoint loads onto any device
PLAY_MAY_TAKE = {"test_episodes", "seed", "device", "progress", "env", "torch_threads"}   # the rest is the saved run's
# Settings beyond the paper that no recipe and no README claim uses, retired: (the value that meant off, the
# commit that last had them, the page that measured them). Their curves stay reproducible from that commit.
RETIRED = {"bc_mean_kept": (False, "44cd22b", "results/stack_search/README.md"),
           "bc_half_life": (0, "44cd22b", "results/stack2_confirm/README.md"),
           "self_imitation": (0, "44cd22b", "results/stack3/README.md")}


def retired_flag_error(name: str) -> UsageError:
    off, commit, page = RETIRED[name]
    return UsageError(f"--{name.replace('_', '-')} was retired after commit {commit} (measured in {page}, where it was not "
                      f"a lead); run it from a checkout of that commit")


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(description=__doc__.split("\n")[0], formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    for f in dataclasses.fields(Config):
        flag = "--" + f.name.replace("_", "-")
        kw = {"default": argparse.SUPPRESS, "help": f.metadata["help"]}
        if f.type == "bool":
            p.add_argument(flag, action=argparse.BooleanOptionalAction, **kw)
        else:
            typ = {"int": int, "float": float, "str": str, "int | None": int, "float | None": float}[f.type]
            p.add_argument(flag, type=typ, **kw)
    p.add_argument("--recipe", metavar="NAME", help="train a recipe: a configuration that a README result rests on "
                   "(python oe.py --recipes lists them); flags after it override it")
    p.add_argument("--recipes", action="store_true", help="list the recipes, what each reached and its wall time")
    p.add_argument("--resume", metavar="RUN_DIR", help="continue the run whose checkpoint is in RUN_DIR")
    p.add_argument("--play", metavar="CKPT", help="evaluate a checkpoint (file or run dir) and exit")
    p.add_argument("--video", metavar="FILE", help="with --play: render --video-episodes test episodes to an .mp4 "
                   "or .gif (border green on success, red on failure) instead of scoring")
    p.add_argument("--video-episodes", type=int, help=f"episodes in the --video (default 3, at most {MAX_VIDEO_EPISODES})")
    p.add_argument("--export-policy", nargs=2, metavar=("CKPT", "FILE"), help="write the policy of a checkpoint "
                   "(its acting networks, normalisers and config; no replay buffer) to FILE, for --play")
    p.add_argument("--target-policy", action="store_true", help="with --play or --video: the target networks "
                   "act (the Polyak average the critic's targets use) instead of the trained ones")
    return p


# The range of every numeric Config field (a test keeps this complete); NaN and infinities are refused too.
AT_LEAST_1 = ("n_bits", "epochs", "cycles", "num_envs", "optim_steps", "test_episodes", "hidden", "layers",
              "batch_size", "buffer_size", "her_k", "n_demos", "demo_rows", "torch_threads")
AT_LEAST_0 = ("seed", "action_l2", "noise_eps", "lambda1", "lambda2", "qfilter_margin", "actor_weight_decay",
              "target_noise")
ABOVE_0 = ("lr_actor", "lr_critic", "clip_obs", "norm_clip", "norm_eps")
IN_0_1 = ("polyak", "random_eps", "reset_prob")          # probabilities and the averaging weight: [0, 1]
IN_0_1_OPEN = ("gamma",)                                  # [0, 1): returns are clipped to r_min / (1 - gamma)
# The largest value of each integer setting that a machine can hold (networks, buffers and batches of that size
# fit in memory; seeds fit the generators), far above any run's: beyond it a setting is refused, not tried.
AT_MOST = {"n_bits": 1_000, "epochs": 1_000_000, "cycles": 1_000_000, "num_envs": 256, "optim_steps": 100_000,
           "test_episodes": 1_000_000, "hidden": 4_096, "layers": 32, "batch_size": 65_536, "buffer_size": 10_000_000,
           "her_k": 1_000, "n_demos": 100_000, "demo_rows": 65_535, "torch_threads": 256, "seed": 2**32 - 1}
MAX_VIDEO_EPISODES = 100    # each episode's frames are held in memory (~17 MB) until the video is written


def check_ranges(given: dict):
    """Every given numeric flag within its range, or a one-line UsageError naming it."""
    for name, v in given.items():
        flag = "--" + name.replace("_", "-")
        if v is None or isinstance(v, (bool, str)):
            continue
        if not math.isfinite(v):
            raise UsageError(f"{flag} must be a finite number, got {v}")
        for group, ok, text in ((AT_LEAST_1, v >= 1, "at least 1"), (AT_LEAST_0, v >= 0, "at least 0"),
                                (ABOVE_0, v > 0, "above 0"), (IN_0_1, 0 <= v <= 1, "in [0, 1]"),
                                (IN_0_1_OPEN, 0 <= v < 1, "in [0, 1)")):
            if name in group and not ok:
                raise UsageError(f"{flag} must be {text}, got {v:g}")
        if name in AT_MOST and v > AT_MOST[name]:
            raise UsageError(f"{flag} must be at most {AT_MOST[name]:,}, got {v:,}")


def method_name(cfg: Config) -> str:
    """The method part of the default run directory: the method, each part of it turned off, each flag
    beyond the paper and an actor learning rate other than the paper's (two runs that differ in one of them
    get different directories)."""
    tweaks = (f"-lra{cfg.lr_actor:g}" if cfg.lr_actor != Config.lr_actor else "") + \
        (f"-wd{cfg.actor_weight_decay:g}" if cfg.actor_weight_decay else "") + \
        ("-goalrel" if cfg.goal_relative else "") + \
        ("-demohindsight" if cfg.demo_hindsight else "")
    if cfg.bc_only:
        return "bc" + tweaks
    if not cfg.uses_demos:
        dqn = env_id(cfg.env) == "BitFlip-v0" and cfg.discrete_bitflip     # DQNAgent learns it
        if cfg.her:
            return ("her-dqn" if dqn else "her") + tweaks
        return ("dqn" if dqn else "ddpg") + tweaks
    off = [n for n, on in (("bc", cfg.bc), ("qfilter", cfg.qfilter), ("resets", cfg.resets)) if not on]
    return "oe" + "".join(f"-no{n}" for n in off) + \
        (f"-qmargin{cfg.qfilter_margin:g}" if cfg.qfilter_margin else "") + \
        (f"-tnoise{cfg.target_noise:g}" if cfg.target_noise else "") + ("-normdemos" if cfg.norm_demos_only else "") + \
        tweaks


# Config fields that method_name already names, and those left out of a run dir's name: the seed has its own
# part, and a run trained to more epochs, on another device or with other threads is the same run continued
NAMED_BY_METHOD = {"env", "n_bits", "discrete_bitflip", "her", "bc", "qfilter", "resets", "bc_only", "qfilter_margin",
                   "target_noise", "norm_demos_only", "lr_actor", "actor_weight_decay", "goal_relative", "demo_hindsight"}
NOT_IN_RUN_NAME = {"seed", "epochs", "run_dir", "progress", "torch_threads", "device"}


def settings_name(cfg: Config) -> str:
    """The part of the default run dir after the method: every other setting that differs from its default
    ("-reset-prob0.5-precision-bf16"), so that no two runs of different settings share a directory."""
    defaults, parts = Config(), []
    for f in dataclasses.fields(Config):
        value = getattr(cfg, f.name)
        if f.name in NAMED_BY_METHOD | NOT_IN_RUN_NAME or value == getattr(defaults, f.name):
            continue
        if f.name == "demos" and value == "none":
            continue                                    # method_name says it: her, ddpg, dqn
        flag = f.name.replace("_", "-")
        if isinstance(value, bool):
            parts.append(flag if value else "no-" + flag)
        elif isinstance(value, str):
            stem = os.path.splitext(os.path.basename(value))[0] if f.name == "demos" and ":" not in value else value
            parts.append(f"{flag}-{re.sub(r'[^A-Za-z0-9_.]+', '-', stem).strip('-.') or 'x'}")
        else:
            parts.append(f"{flag}{value:g}")
    return "".join("-" + p for p in parts)


def config_from_args(given: dict) -> Config:
    """A Config from explicitly given flags, refusing values and combinations that cannot work."""
    check_ranges(given)
    cfg = Config(**given)
    env_id(cfg.env)
    if env_id(cfg.env) != "BitFlip-v0" and "n_bits" in given:
        raise UsageError("--n-bits applies only to --env BitFlip")
    if env_id(cfg.env) != "BitFlip-v0" and "discrete_bitflip" in given:
        raise UsageError("--discrete-bitflip applies only to --env BitFlip")
    if env_id(cfg.env) == "BitFlip-v0" and cfg.discrete_bitflip and cfg.uses_demos:
        raise UsageError("demonstrations train DDPG's actor; BitFlip's discrete actions are learnt by DQN: "
                         "add --no-discrete-bitflip or --demos none")
    if not env_id(cfg.env).startswith("FetchStack") and "reward" in given:
        raise UsageError("--reward applies only to --env FetchStack")
    if cfg.reward not in ("sparse", "step"):
        raise UsageError(f"--reward must be sparse or step, got {cfg.reward!r}")
    if cfg.precision not in ("fp32", "bf16", "auto"):
        raise UsageError(f"--precision must be fp32, bf16 or auto, got {cfg.precision!r}")
    check_device(cfg.device)
    if cfg.her_strategy not in ("final", "future"):
        raise UsageError(f"--her-strategy must be final or future, got {cfg.her_strategy!r}")
    if not cfg.uses_demos:
        demo_flags = [n for n in ("bc", "qfilter", "resets", "reset_prob", "n_demos", "demo_rows", "qfilter_margin",
                                        "norm_demos_only",
                                        "demo_hindsight")
                      if n in given]
        if demo_flags:
            raise UsageError(f"--{demo_flags[0].replace('_', '-')} needs demonstrations, but --demos is none")
    elif cfg.demo_rows >= cfg.resolved().batch_size:
        raise UsageError(f"--demo-rows ({cfg.demo_rows}) must be smaller than the batch size "
                         f"({cfg.resolved().batch_size})")
    if "reset_prob" in given and not cfg.resets:
        raise UsageError("--reset-prob sets how often --resets happen, which --no-resets turns off")
    if cfg.qfilter_margin and not (cfg.bc and cfg.qfilter) or cfg.qfilter_margin and cfg.bc_only:
        raise UsageError("--qfilter-margin widens the Q-filter: it needs --bc and --qfilter (and a critic: "
                         "not --bc-only)")
    if "qfilter" in given and cfg.qfilter and not cfg.bc:
        raise UsageError("--qfilter filters the BC loss, which --no-bc turns off")
    if not cfg.her and not cfg.demo_hindsight and {"her_strategy", "her_k"} & set(given):   # harmless: said
        print(f"warning: --{sorted({'her_strategy', 'her_k'} & set(given))[0].replace('_', '-')} sets HER's "
              "relabelling, which --no-her turns off: it has no effect here", file=sys.stderr)
    if not cfg.run_dir.strip() and "run_dir" in given:
        raise UsageError("--run-dir names no folder: give a path, or leave it out for runs/<env>-<method>-s<seed>")
    if cfg.bc_only:
        if not cfg.uses_demos:
            raise UsageError("--bc-only needs demonstrations, but --demos is none")
        if "lambda1" in given:
            raise UsageError("--bc-only has no RL term, so --lambda1 (its weight) cannot go with it")
        clash = [n for n in ("qfilter", "resets") if n in given] + (["no-bc"] if not cfg.bc else []) + \
            (["her_strategy"] if "her_strategy" in given and not cfg.demo_hindsight else [])  # its rows' relabelling
        if clash:
            raise UsageError(f"--bc-only has no critic, reward or resets, so --{clash[0].replace('_', '-')} "
                             f"cannot go with it")
    if cfg.norm_demos_only and cfg.bc_only:
        raise UsageError("--norm-demos-only fits the normaliser to the demos alone, which BC alone's always is")
    if cfg.target_noise and (cfg.bc_only or env_id(cfg.env) == "BitFlip-v0" and cfg.discrete_bitflip):
        raise UsageError("--target-noise smooths the target action pi'(s') of DDPG's critic: --bc-only has no "
                         "critic, and BitFlip's DQN no actor (add --no-discrete-bitflip)")
    actor_flags = [n for n in ("lr_actor", "actor_weight_decay") if n in given]
    if env_id(cfg.env) == "BitFlip-v0" and cfg.discrete_bitflip and actor_flags:
        raise UsageError(f"--{actor_flags[0].replace('_', '-')} sets DDPG's actor; BitFlip's discrete actions are "
                         "learnt by DQN, which has none (add --no-discrete-bitflip)")
    if not cfg.run_dir:
        name = cfg.env + (str(cfg.n_bits) if env_id(cfg.env) == "BitFlip-v0" else "")
        cfg.run_dir = os.path.join("runs", f"{name}-{method_name(cfg)}{settings_name(cfg)}-s{cfg.seed}")
    return cfg


def check_device(device: str):
    if device not in ("cpu", "cuda", "auto"):
        raise UsageError(f"--device must be cpu, cuda or auto, got {device!r}")
    if device == "cuda" and not torch.cuda.is_available():
        raise UsageError("--device cuda, but torch sees no CUDA device here (use --device cpu or auto)")
    if device != "cpu" and torch.cuda.is_available() and world()[1] > 1:
        raise UsageError("torchrun workers average gradients with gloo on the CPU; run them with --device cpu")


FIELD_TYPES = {"int": (int,), "float": (int, float), "str": (str,), "bool": (bool,), "int | None": (int, type(None)),
               "float | None": (int, float, type(None))}
CHOICES = {"reward": ("sparse", "step"), "precision": ("fp32", "bf16", "auto"), "device": ("cpu", "cuda", "auto"),
           "her_strategy": ("final", "future")}


def check_config_types(config: dict):
    """Every value of a stored config of the type its Config field declares (a bool is no number here)."""
    for f in dataclasses.fields(Config):
        if f.name in config:
            v = config[f.name]
            if not isinstance(v, FIELD_TYPES[f.type]) or isinstance(v, bool) and f.type != "bool":
                raise UsageError(f"its config's {f.name} is {v!r}, not of type {f.type}")


def check_choices(cfg: Config):
    """The settings that name one of a few choices name one of them."""
    for name, choices in CHOICES.items():
        if getattr(cfg, name) not in choices:
            raise UsageError(f"its config's {name} is {getattr(cfg, name)!r}, not one of {', '.join(choices)}")
    if cfg.uses_demos and cfg.demo_rows >= cfg.resolved().batch_size:
        raise UsageError(f"its config's demo_rows ({cfg.demo_rows}) is not below its batch size")


def check_normalisers(ckpt: dict):
    """The normalisers' statistics (where the checkpoint has them) of the sizes of its o and g."""
    for name, size in zip(NORMALISERS, (ckpt["dims"]["o"], ckpt["dims"]["g"])):
        norm = ckpt["agent"].get(name, {})
        if name in ckpt["agent"] and not (isinstance(norm, dict) and isinstance(norm.get("count"), int) and all(
                isinstance(norm.get(k), torch.Tensor) and tuple(norm[k].shape) == (size,) for k in ("sum", "sumsq"))):
            raise UsageError(f"its {name} is not the statistics of {size} inputs")


def check_counters(ckpt: dict):
    """Its counters non-negative integers and its history one row (a dict) per epoch."""
    for key in ("epoch", "env_steps", "optim_steps"):
        if not isinstance(ckpt[key], int) or isinstance(ckpt[key], bool) or ckpt[key] < 0:
            raise UsageError(f"its {key} is {ckpt[key]!r}, not a count")
    history = ckpt["history"]
    if not isinstance(history, list) or len(history) != ckpt["epoch"] or not all(isinstance(r, dict) for r in history):
        raise UsageError(f"its history is not one row per epoch ({ckpt['epoch']})")


def checkpoint_for(path: str, given: dict) -> dict:
    """The checkpoint at path (a file or a run dir), refused if --env names another env or if its
    config is not one this oe.py can run."""
    ckpt = load_checkpoint(path)
    for name, (off, _, _) in RETIRED.items():      # a retired setting at its off value is the paper's: drop it
        if name in ckpt["config"]:
            if ckpt["config"][name] != off:
                raise UsageError(f"checkpoint {path} was trained with a retired setting: {retired_flag_error(name)}")
            del ckpt["config"][name]
    unknown = sorted(set(ckpt["config"]) - {f.name for f in dataclasses.fields(Config)})
    if unknown:
        raise UsageError(f"checkpoint {path} has config keys this oe.py does not know: {', '.join(map(repr, unknown))}")
    try:
        check_config_types(ckpt["config"])
        check_ranges(ckpt["config"])
        env_id(ckpt["config"].get("env", ""))
        check_choices(Config(**ckpt["config"]))
        check_counters(ckpt)
        check_normalisers(ckpt)
    except UsageError as e:
        raise UsageError(f"checkpoint {path} is malformed: {e}") from None
    if "env" in given and env_id(given["env"]) != ckpt["env_id"]:
        raise UsageError(f"checkpoint {path} is for {ckpt['env_id']}, not {env_id(given['env'])}")
    return ckpt


def play_test_episodes(envs: list, agent, dims: dict, n_episodes: int, rng: np.random.Generator) -> dict:
    """n test episodes of the deterministic policy (no noise, no resets): per episode, success at the
    last step, the step at which the goal was first met (nan if never), the achieved and desired goals
    at the last step (to tell which blocks of a tower were in place), and its observations (T + 1) and
    actions (T) (to tell how it ended: results/stack2_giveups/give_ups.py)."""
    success, first, achieved, desired, observations, actions = [], [], [], [], [], []
    while len(success) < n_episodes:
        ep, stats = rollout(envs, agent, dims, rng, explore=False)
        success.extend(stats["success"])
        first.extend(stats["first_success"])
        achieved.extend(ep["ag"][:, -1])
        desired.extend(ep["g"][:, -1])
        observations.extend(ep["o"])
        actions.extend(ep["u"])
    return {"success": np.asarray(success[:n_episodes], np.float64), "first_success": np.asarray(first[:n_episodes]),
            "final_achieved_goal": np.asarray(achieved[:n_episodes]), "goal": np.asarray(desired[:n_episodes]),
            "observations": np.asarray(observations[:n_episodes]), "actions": np.asarray(actions[:n_episodes])}


def play(path: str, given: dict, target_policy: bool = False) -> dict:
    """Test a saved policy: its success rate and the median step at which successful episodes first
    met their goal (the "episode length to success" of Section VI's comparison with the demonstrator)."""
    return play_checkpoint(checkpoint_for(path, given), path, given, target_policy)


def play_checkpoint(ckpt: dict, path: str, given: dict, target_policy: bool = False) -> dict:
    """play() on a checkpoint dict already loaded from path (results/stack_search/critic_ascent.py plays
    one whose agent it has trained further)."""
    check_device(given.get("device", "cpu"))
    cfg = dataclasses.replace(Config(**ckpt["config"]), demos="none", device=given.get("device", "cpu"),
                              **{k: v for k, v in given.items() if k in ("test_episodes", "seed")})
    run = Run(cfg)
    if ckpt["dims"] != run.dims:
        raise UsageError(f"checkpoint {path} has dimensions {ckpt['dims']}, env has {run.dims}")
    load_agent(run, ckpt, path, target_policy)
    print(f"playing {cfg.test_episodes} test episodes of {path} ({env_id(cfg.env)})"
          f"{', its target policy' if target_policy else ''}", file=sys.stderr, flush=True)
    episodes = play_test_episodes(run.eval_envs, run.agent, run.dims, cfg.test_episodes, run.rng)
    result = summarise_episodes(episodes["success"], episodes["first_success"])
    stack = run.eval_envs[0].unwrapped
    if hasattr(stack, "blocks_at_target"):     # a tower: which of its blocks end up in place
        in_place = stack.blocks_at_target(episodes["final_achieved_goal"], episodes["goal"])
        result["blocks_in_place"] = in_place.mean(0).tolist()
    return result


def load_agent(run: Run, ckpt: dict, path: str, target_policy: bool = False):
    """The checkpoint's networks and normalisers into run.agent, or one line saying why they do not fit.
    target_policy: run.agent becomes its target policy (Agent.target_policy: the Polyak average theta' acts)."""
    acting = run.agent.POLICY[1 if target_policy else 0]
    missing = [k for k in (acting,) + NORMALISERS if k not in ckpt["agent"]]
    if missing:     # nothing may act with freshly initialised weights in the checkpoint's name
        raise UsageError(f"checkpoint {path} holds no {', '.join(missing)}: it has no policy to play")
    try:
        run.agent.load_state_dict(ckpt["agent"])
    except (KeyError, TypeError, ValueError, RuntimeError, AttributeError) as e:
        raise UsageError(f"checkpoint {path}: its agent does not fit the networks of its config "
                         f"({type(e).__name__}: {e})".splitlines()[0]) from None
    if target_policy:
        run.agent = run.agent.target_policy()


def play_video(path: str, given: dict, video_path: str, episodes: int, target_policy: bool = False) -> list:
    """Render `episodes` deterministic test episodes of a saved policy to video_path; their successes."""
    import video
    ckpt = checkpoint_for(path, given)
    cfg = dataclasses.replace(Config(**ckpt["config"]), demos="none", device="cpu",
                              **{k: v for k, v in given.items() if k == "seed"})
    run = Run(cfg)
    load_agent(run, ckpt, path, target_policy)
    env = make_env(cfg, render_size=video.SIZE)

    def policy(obs):
        return run.agent.act(obs["observation"][None], obs["desired_goal"][None], False, run.rng)[0]
    frames, successes = video.record_episodes(env, lambda: policy, episodes, seed=cfg.seed * 10_000 + 5_000,
                                              progress=given.get("progress", True))
    write_atomically(video_path, lambda tmp: video.write(tmp, frames), "video")
    return successes


def export_policy(path: str, out: str, given: dict) -> int:
    """--export-policy CKPT FILE: the checkpoint's policy alone (runlog.policy_state), refused over an
    existing file; the run it came from is untouched."""
    if given:
        raise UsageError("--export-policy copies a checkpoint's policy as it is; it takes no training flags")
    if os.path.exists(out):
        raise UsageError(f"{out} exists; choose another name (policy files are never overwritten)")
    check_writable(out, "policy file")
    ckpt = checkpoint_for(path, given)
    acting = agent_class(ckpt["dims"]).POLICY
    write_atomically(out, lambda tmp: torch.save(policy_state(ckpt, acting), tmp), "policy file")
    print(f"{out}: the policy of {path} ({ckpt['env_id']}, epoch {ckpt['epoch']}, {ckpt['env_steps']:,} env steps), "
          f"{os.path.getsize(out) / 1e6:.1f} MB")
    return 0


def cli(main_fn=None, argv=None) -> int:
    """Run a command's main (oe.py's by default) with bad input reported as one line on stderr and
    exit status 2, never a traceback. demos.py and benchmark.py use it too."""
    init_from_environment()
    try:
        return (main_fn or main)(argv)
    except (UsageError, DemoFileError) as e:
        print(f"error: {one_line(str(e))}", file=sys.stderr)
        return 2
    except TrainingFault as e:
        print(f"error: {one_line(str(e))}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("interrupted; continue with --resume", file=sys.stderr)
        return 130


NON_FINITE = re.compile(r"-(inf|infinity|nan)", re.IGNORECASE)


def joined_negative_values(argv: list[str]) -> list[str]:
    """`--gamma -inf` as `--gamma=-inf`: argparse takes a word starting with '-' that is not a plain
    negative number for a flag, so the value would not reach the range checks that refuse it in one line."""
    out = []
    for arg in argv:
        if NON_FINITE.fullmatch(arg) and out and out[-1].startswith("--") and "=" not in out[-1]:
            out[-1] = f"{out[-1]}={arg}"
        else:
            out.append(arg)
    return out


def main(argv=None) -> int:
    try:
        recipe, argv = recipes.expand(joined_negative_values(sys.argv[1:] if argv is None else list(argv)))
    except ValueError as e:
        raise UsageError(str(e)) from None
    for arg in argv:
        name = recipes.flag_name(arg).replace("-", "_")
        if arg.startswith("--") and name in RETIRED:
            raise retired_flag_error(name)
    args = build_parser().parse_args(argv)
    if args.recipes:
        print(recipes.listing())
        return 0
    if recipe and (args.play or args.resume):
        raise UsageError(f"--recipe starts a training run; {'--play' if args.play else '--resume'} takes the "
                         "saved run's own configuration")
    if recipe:
        print(f"recipe {recipe.name}: python oe.py {' '.join(argv)}", flush=True)
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(Config) if hasattr(args, f.name)}
    check_ranges(given)                 # in every mode: --play and --resume take flags too
    if args.video_episodes is not None and not args.video:
        raise UsageError("--video-episodes sets how many episodes --video renders: give it with --video FILE")
    args.video_episodes = 3 if args.video_episodes is None else args.video_episodes
    if not 1 <= args.video_episodes <= MAX_VIDEO_EPISODES:
        raise UsageError(f"--video-episodes must be in [1, {MAX_VIDEO_EPISODES}], got {args.video_episodes}")
    if args.video and not args.play:
        raise UsageError("--video renders a saved policy: give it with --play RUN_DIR")
    if args.target_policy and not args.play:
        raise UsageError("--target-policy chooses which saved policy --play tests: give it with --play RUN_DIR")
    if args.export_policy:
        return export_policy(*args.export_policy, given)
    if args.play and set(given) - PLAY_MAY_TAKE:
        flag = sorted(set(given) - PLAY_MAY_TAKE)[0].replace("_", "-")
        raise UsageError(f"--play tests a saved policy as it was trained; --{flag} does not apply to it (it takes "
                         f"{', '.join('--' + k.replace('_', '-') for k in sorted(PLAY_MAY_TAKE))})")
    if args.play and args.video:
        if os.path.splitext(args.video)[1].lower() not in (".mp4", ".gif"):
            raise UsageError(f"--video writes .mp4 or .gif, not {args.video}")
        if os.path.exists(args.video):
            raise UsageError(f"{args.video} exists; choose another name (videos are never overwritten)")
        check_writable(args.video, "video")
        import video
        video.use_offscreen_gl()
        successes = play_video(args.play, given, args.video, args.video_episodes, args.target_policy)
        print(f"video: {len(successes)} episodes, {sum(successes)} successful -> {args.video}")
        return 0
    if args.play:
        result = play(args.play, given, args.target_policy)
        print("test " + success_text(result))
        if "blocks_in_place" in result:
            print("blocks in place at the end, bottom first: " + " ".join(f"{f:.2f}" for f in result["blocks_in_place"]))
        return 0
    if args.resume:
        ckpt = checkpoint_for(args.resume, given)
        if is_policy(ckpt):
            raise UsageError(f"{args.resume} is a policy file: it plays (--play), but holds no replay buffer, "
                             "critic or optimiser to resume training from")
        agent = agent_class(ckpt["dims"])
        missing = [k for k in agent.NETWORKS + agent.OPTIMISERS + NORMALISERS if k not in ckpt["agent"]]
        if missing or not (ckpt.get("workers") or "buffer" in ckpt):
            raise UsageError(f"checkpoint {args.resume} lacks {', '.join(missing) or 'its replay buffers (workers)'}: "
                             "not a whole run to continue")
        saved = ckpt["config"]
        defaults = {f.name: f.default for f in dataclasses.fields(Config)}   # a field newer than the checkpoint
        for k, v in given.items():
            was = saved.get(k, defaults[k])
            if k not in RESUME_MAY_CHANGE and k != "env" and v != was:
                raise UsageError(f"--{k.replace('_', '-')} cannot change on --resume (checkpoint has {was!r})")
        # the run continues where its checkpoint is (which may have been moved or copied), never in the
        # directory it was first started in
        run_dir = args.resume if os.path.isdir(args.resume) else os.path.dirname(args.resume) or "."
        cfg = Config(**{**saved, **{k: given[k] for k in given if k in RESUME_MAY_CHANGE}, "run_dir": run_dir})
        check_device(cfg.device)
        if ckpt["epoch"] >= cfg.epochs:
            print(f"{args.resume} is trained to epoch {ckpt['epoch']} of {cfg.epochs}: nothing to do; to train it "
                  f"further, give the epochs it should reach: --resume {args.resume} --epochs {ckpt['epoch'] + 10}")
            return 0
        if world()[0] == 0:
            print(f"resuming {cfg.run_dir} at epoch {ckpt['epoch']} of {cfg.epochs}", flush=True)
            demos.ensure_cached(cfg)
        barrier()
        train(cfg, resume=ckpt)
        return 0
    cfg = config_from_args(given)
    if os.path.exists(os.path.join(cfg.run_dir, CHECKPOINT)):
        raise UsageError(f"{cfg.run_dir} already holds a run: continue it with --resume {cfg.run_dir} "
                         f"or choose another --run-dir")
    if os.path.exists(cfg.run_dir) and not os.path.isdir(cfg.run_dir):
        raise UsageError(f"--run-dir {cfg.run_dir} is a file, not a directory")
    earlier = [f for f in ("config.json", "progress.csv") if os.path.exists(os.path.join(cfg.run_dir, f))]
    if earlier:
        raise UsageError(f"{cfg.run_dir} holds {' and '.join(earlier)} of an earlier run but no checkpoint to resume; "
                         f"choose another --run-dir or remove them (nothing is overwritten)")
    check_writable(os.path.join(cfg.run_dir, "config.json"), "run directory")
    rank, workers = world()
    if rank == 0:
        print(f"{cfg.run_dir}: {method_name(cfg)} on {env_id(cfg.env)}, seed {cfg.seed}"
              + (f", {workers} workers" if workers > 1 else ""), flush=True)
        if cfg.precision == "bf16" and cfg.torch_device.type == "cpu" and not native_bf16_matmuls():
            print("note: this CPU has no native bf16 matmuls (AMX or AVX512-BF16), so --precision bf16 is "
                  "emulated here and slower than fp32 (measured 3x on a Skylake VM); --precision auto picks "
                  "fp32 on such a CPU", flush=True)
        demos.ensure_cached(cfg)        # the scripted demos of --demos auto, made once by rank 0
    barrier()
    train(cfg)
    return 0
