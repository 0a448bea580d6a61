"""Scripted demonstrators for the Fetch tasks, and the command that records demonstration files.

The paper's demonstrations came from people in virtual reality; here they come from scripted
policies that read only the observation (never the simulator), as a person reads the scene.

    python demos.py --env FetchPickAndPlace --episodes 100 --out demos/pick.npz
    python demos.py --env FetchPickAndPlace --describe demos/pick.npz    # success, steps to success

The file format, its checks and the safe import of OpenAI baselines' files are in demo_file.py.
"""
from __future__ import annotations

import dataclasses
import math
import os
import sys
from dataclasses import dataclass

import mujoco
import numpy as np

import demo_file
from errors import OneLineParser
import envs
import errors
import runlog
import oe
from demo_file import ARRAY_KEYS, DEMO_SEED, STATE_KEYS, Demos, cache_path, load, save  # noqa: F401 (used by callers)

# ----------------------------------------------------------------------------------------------
# Scripted demonstrators. Observation layout of the Fetch tasks with an object (25 numbers):
# grip_pos 0:3, object_pos 3:6, object_rel_pos 6:9, gripper_state 9:11, object_rot 11:14,
# object_velp 14:17, object_velr 17:20, grip_velp 20:23, gripper_vel 23:25.
# ----------------------------------------------------------------------------------------------

GAIN = 10.0                 # action per metre of error: a full action moves the gripper 5 cm
OPEN, CLOSE = 1.0, -1.0
GIVE_UP = np.array([0.0, 0.0, 0.0, OPEN], np.float32)   # an imperfect demonstrator that gave up: still, open
ALIGN_XY = 0.01             # m: gripper above the object to within this before descending
GRASP_Z = 0.01              # m: gripper at the object's height to within this before closing
GRASPED_WIDTH = 0.06        # sum of the two finger joints (m): closed on a 5 cm block is about 0.05
HOVER = 0.05                # m above the object while lining up


def _move(err: np.ndarray, grip: float) -> np.ndarray:
    return np.concatenate([np.clip(GAIN * err, -1.0, 1.0), [grip]]).astype(np.float32)


def pick_and_place_policy(obs: dict) -> np.ndarray:
    """Line up above the block, descend, close, carry the block to the goal. Stateless, so it
    re-grasps a dropped block and works from any state, demo resets included."""
    o, goal = obs["observation"], obs["desired_goal"]
    grip, block, rel, width = o[0:3], o[3:6], o[6:9], o[9:11].sum()
    at_block = np.linalg.norm(rel[:2]) < ALIGN_XY and abs(rel[2]) < GRASP_Z
    if at_block and width < GRASPED_WIDTH:                     # holding it: carry it to the goal
        return _move(goal - block, CLOSE)
    if at_block:                                               # around it: close the fingers
        return _move(rel, CLOSE)
    if np.linalg.norm(rel[:2]) < ALIGN_XY:                     # above it: descend, fingers open
        return _move(rel, OPEN)
    hover = block + np.array([0.0, 0.0, HOVER]) - grip         # elsewhere: fly above it
    return _move(hover, OPEN)


PUSH_BEHIND = 0.06          # m behind the block's centre (half block 0.025 + fingertip and margin)
PUSH_LINE = 0.02            # m off the pushing line before lining up again
PUSH_SPEED = 0.6            # largest action while pushing (3 cm a step): faster and the block slides on
PUSH_CONTACT = 0.035        # m from the block's centre to the fingertips' centre when touching it
PUSH_STEP = 0.03            # m ahead of the contact point the pushing gripper aims
PUSH_LOW = 0.008            # m above the block's centre at most when pushing (higher tips it over)
PUSH_NEAR = 0.1             # m: closer than this to the block, rise before moving sideways
PUSH_HOVER = 0.08           # m above the block's centre when flying over it (the fingers reach below)


def push_policy(obs: dict) -> np.ndarray:
    """Get behind the block on the line from the goal through the block (going over the block, not
    through it), then push along that line. Stateless, so it lines up again whenever the block
    drifts off the line."""
    o, goal = obs["observation"], obs["desired_goal"]
    grip, block = o[0:3], o[3:6]
    to_goal = goal[:2] - block[:2]
    dist = np.linalg.norm(to_goal)
    direction = to_goal / max(dist, 1e-6)
    behind = block[:2] - PUSH_BEHIND * direction
    off = grip[:2] - behind
    along = off @ direction                                    # > 0: between behind point and block
    lateral = np.linalg.norm(off - along * direction)
    low = grip[2] < block[2] + PUSH_LOW
    if low and lateral < PUSH_LINE and -PUSH_LINE < along < PUSH_BEHIND:   # on the line: push
        # aim just ahead of the contact point behind the block's centre, re-centred every step
        target = block[:2] + direction * (min(dist, PUSH_STEP) - PUSH_CONTACT)
        err = np.concatenate([target, [block[2]]]) - grip
        return np.concatenate([np.clip(GAIN * err, -PUSH_SPEED, PUSH_SPEED), [CLOSE]]).astype(np.float32)
    if np.linalg.norm(off) < PUSH_LINE:                        # above the behind point: go down
        return _move(np.concatenate([behind, [block[2]]]) - grip, CLOSE)
    near = np.linalg.norm(grip[:2] - block[:2]) < PUSH_NEAR
    if near and grip[2] < block[2] + 0.8 * PUSH_HOVER:        # low beside the block: rise first
        return _move(np.array([0.0, 0.0, block[2] + PUSH_HOVER - grip[2]]), CLOSE)
    return _move(np.concatenate([behind, [block[2] + PUSH_HOVER]]) - grip, CLOSE)


PLACED = 0.02               # m from its target: a block counts as placed (the task allows 0.05)
RELEASE = 0.008             # m from its target: open the fingers
CLEARANCE = 0.035           # m above its target a carried block travels (clears the tower below it)
LEVEL = 0.01                # m: below travel height by more than this, go straight up first
GRASPED_MIN = 0.02          # finger sum (m) below which the fingers closed on nothing
FINGER_CLEARANCE = 0.08     # m above the highest block the open gripper travels sideways


def stack_policy(obs: dict) -> np.ndarray:
    """Stack the blocks in order: take the lowest block not on its target, carry it up, over and down
    onto the tower, let go; go up before moving sideways. Stateless: a dropped or knocked block
    is simply the next one not at its target, and is picked up again."""
    o, goal = obs["observation"], obs["desired_goal"]
    n = len(goal) // 3
    grip, width = o[0:3], o[3 + 6 * n:5 + 6 * n].sum()
    blocks, targets = o[3:3 + 3 * n].reshape(n, 3), goal.reshape(n, 3)
    rel = blocks - grip                                        # (n, 3)
    in_hand = (np.linalg.norm(rel[:, :2], axis=1) < ALIGN_XY) & (np.abs(rel[:, 2]) < GRASP_Z)
    holding = in_hand & (GRASPED_MIN < width < GRASPED_WIDTH)
    error = np.linalg.norm(blocks - targets, axis=1)
    if holding.any() and error[holding.argmax()] > RELEASE:   # carry what is in hand until it is placed
        i = int(holding.argmax())
    elif (error > PLACED).any():
        i = int(np.flatnonzero(error > PLACED)[0])             # the lowest block not on the tower
    else:                                                      # tower done: open and back off upwards
        return _move(np.array([0.0, 0.0, blocks[:, 2].max() + FINGER_CLEARANCE - grip[2]]), OPEN)
    block, target = blocks[i], targets[i]
    if holding[i]:
        if error[i] < RELEASE:
            return _move(np.zeros(3), OPEN)
        travel = target[2] + CLEARANCE
        if np.linalg.norm(target[:2] - block[:2]) > ALIGN_XY:  # not above the tower yet
            if block[2] < travel - LEVEL:
                return _move(np.array([0.0, 0.0, travel - block[2]]), CLOSE)
            return _move(np.array([*(target[:2] - block[:2]), travel - block[2]]), CLOSE)
        return _move(target - block, CLOSE)                    # above it: down onto the tower
    if in_hand[i]:
        return _move(rel[i], CLOSE)
    if np.linalg.norm(rel[i, :2]) < ALIGN_XY:
        return _move(rel[i], OPEN)
    safe = blocks[:, 2].max() + FINGER_CLEARANCE               # fly above every block, open
    if grip[2] < safe - LEVEL and np.linalg.norm(rel[i, :2]) > 2 * ALIGN_XY:
        return _move(np.array([0.0, 0.0, safe - grip[2]]), OPEN)
    return _move(np.array([*(block[:2] - grip[:2]), max(safe, block[2] + HOVER) - grip[2]]), OPEN)


DEMONSTRATORS = {"FetchPickAndPlace-v4": pick_and_place_policy, "FetchPush-v4": push_policy,
                 **{f"FetchStack{n}-v0": stack_policy for n in range(1, 7)}}


@dataclass
class Imperfections:
    """Ways to make a demonstrator worse on purpose, the cases the Q-filter is for (Section IV-C).

    noise:        std of Gaussian noise added to every action (then clipped to [-1, 1])
    slowdown:     the arm moves this many times slower (position actions divided by it)
    detour:       first fly to a random point this far (m) from the start, then do the task
    success_rate: the demonstrator gives up (stops moving, opens) at a random step in a fraction
                  1 - success_rate of the episodes, so that about that fraction succeeds
    """
    noise: float = 0.0
    slowdown: float = 1.0
    detour: float = 0.0
    success_rate: float = 1.0

    def any(self) -> bool:
        return self != Imperfections()


class ImperfectDemonstrator:
    """A scripted policy with Imperfections; one instance per episode (it keeps the detour's progress)."""

    def __init__(self, policy, imperfect: Imperfections, rng: np.random.Generator, horizon: int):
        self.policy, self.imp, self.rng = policy, imperfect, rng
        self.give_up_at = int(rng.integers(horizon // 2)) if rng.random() >= imperfect.success_rate else None
        self.waypoint = None
        if imperfect.detour > 0:
            direction = rng.normal(size=3) * [1.0, 1.0, 0.3]
            self.waypoint = direction / np.linalg.norm(direction) * imperfect.detour
        self.t = 0

    def __call__(self, obs: dict) -> np.ndarray:
        grip = obs["observation"][0:3]
        if self.waypoint is not None and self.t == 0:
            self.waypoint = self.waypoint + grip                 # relative to where the gripper starts
        self.t += 1
        if self.give_up_at is not None and self.t > self.give_up_at:
            return GIVE_UP.copy()
        if self.waypoint is not None and np.linalg.norm(self.waypoint - grip) > ALIGN_XY:
            action = _move(self.waypoint - grip, OPEN)
        else:
            self.waypoint = None                                 # reached once: on with the task
            action = self.policy(obs)
        action[:3] /= self.imp.slowdown
        if self.imp.noise > 0:
            action = np.clip(action + self.rng.normal(0.0, self.imp.noise, action.shape), -1.0, 1.0)
        return action.astype(np.float32)


# ----------------------------------------------------------------------------------------------
# Recording and files
# ----------------------------------------------------------------------------------------------


def record(gid: str, episodes: int, seed: int, keep_failures: bool = False,
           imperfect: Imperfections | None = None, perturb: float = 0.0) -> tuple[dict, dict]:
    """Run the demonstrator until `episodes` successful episodes (all attempts if keep_failures).

    perturb > 0 records as DART does (Laskey et al. 2017, beyond the paper): the arm executes the
    demonstrator's action plus Gaussian noise of that std, the file keeps the demonstrator's own action
    as the label. The episodes then visit the states just off the demonstrator's path and show how it
    corrects from them, the variety that human (VR) demonstrations have and scripted ones lack; the
    Imperfections instead change the labels themselves. The price: the critic learns from demo
    transitions whose recorded action is off the executed one by that noise."""
    imperfect = imperfect or Imperfections()
    if gid not in DEMONSTRATORS:
        raise errors.UsageError(f"no scripted demonstrator for {gid}; there is one for {', '.join(DEMONSTRATORS)}")
    env = envs.make_env(oe.Config(env=gid, demos="none"))
    T = env.spec.max_episode_steps
    rng = np.random.default_rng(seed)                # the imperfections' own randomness
    rows = {k: [] for k in ARRAY_KEYS + STATE_KEYS}
    attempts, successes = 0, 0
    from tqdm import tqdm
    bar = tqdm(total=episodes, desc=f"recording {gid} demonstrations", leave=False, disable=not sys.stderr.isatty())
    while len(rows["success"]) < episodes:
        if attempts >= MAX_ATTEMPTS_PER_EPISODE * episodes:
            raise errors.UsageError(f"the demonstrator succeeded in {successes} of {attempts} attempts, short of the "
                                f"{episodes} successful episodes asked for; make it less imperfect or --keep-failures")
        obs, _ = env.reset(seed=seed + attempts)
        policy = ImperfectDemonstrator(DEMONSTRATORS[gid], imperfect, rng, T) if imperfect.any() else DEMONSTRATORS[gid]
        ep = {k: [] for k in ARRAY_KEYS + STATE_KEYS}
        for t in range(T + 1):
            ep["obs"].append(obs["observation"])
            ep["achieved_goal"].append(obs["achieved_goal"])
            for k, v in demo_file.get_sim_state(env).items():
                ep[k].append(v)
            if t == T:
                break
            action = policy(obs)
            ep["desired_goal"].append(obs["desired_goal"])
            ep["actions"].append(action)
            if perturb > 0:
                action = np.clip(action + rng.normal(0.0, perturb, action.shape), -1.0, 1.0).astype(np.float32)
            obs, _, _, _, info = env.step(action)
        attempts += 1
        success = bool(info["is_success"])
        successes += success
        if success or keep_failures:
            for k in ARRAY_KEYS + STATE_KEYS:
                rows[k].append(success if k == "success" else np.array(ep[k]))
            bar.update()
    bar.close()
    arrays = {k: np.array(v, dtype=np.float64 if k in STATE_KEYS else (bool if k == "success" else np.float32))
              for k, v in rows.items()}
    meta = {"env_id": gid, "horizon": T, "demonstrator": DEMONSTRATORS[gid].__name__, "seed": seed,
            "attempts": attempts, "kept_failures": keep_failures, "imperfections": dataclasses.asdict(imperfect),
            "perturb": perturb,
            "demonstrator_success_rate": successes / attempts, "versions": _versions()}
    return arrays, meta


def _versions() -> dict:
    import gymnasium
    import gymnasium_robotics
    return {"mujoco": mujoco.__version__, "gymnasium": gymnasium.__version__,
            "gymnasium_robotics": gymnasium_robotics.__version__, "numpy": np.__version__}


def first_success_steps(demos: Demos, reward_fn) -> np.ndarray:
    """(E,) the step after which each demonstration first met its goal (nan if never): what
    `oe.py --play` measures of a policy, so that policy and demonstrator compare (Section VI)."""
    met = reward_fn(demos.ag[:, 1:], demos.g) == 0                       # (E, T): goal met after step t
    return np.where(met.any(axis=1), met.argmax(axis=1) + 1.0, np.nan)


def to_minari(dataset_id: str, gid: str, demos) -> str:
    """Write `demos` (Demos, or an iterable of them: demo_file.chunks) of env `gid` as a local Minari dataset,
    with the env's rewards and per-step is_success (reward 0: the goal met, as first_success_steps counts it)
    beside the simulator states."""
    env = envs.make_env(oe.Config(env=gid, demos="none"))
    reward_fn = envs.goal_reward_fn(env)

    def parts():
        for d in [demos] if isinstance(demos, Demos) else demos:
            goal_in_force = np.concatenate([d.g[:, :1], d.g], axis=1)     # at the reset, then after each step
            yield d, reward_fn(d.ag[:, 1:], d.g), reward_fn(d.ag, goal_in_force) == 0
    return demo_file.write_minari(dataset_id, parts(), env.spec)


def ensure_cached(cfg: oe.Config):
    """Make the scripted demos that `--demos auto` reads (demo_file.cache_path) if they are not there yet."""
    gid = envs.env_id(cfg.env)
    path = cache_path(gid, cfg.n_demos)
    if cfg.uses_demos and cfg.demos == "auto" and not os.path.isfile(path):
        print(f"making {cfg.n_demos} scripted demonstrations for {gid} -> {path}", flush=True)
        save(path, *record(gid, cfg.n_demos, DEMO_SEED))


def stack_pictures(n_blocks: int, out_dir: str, seed: int = 0) -> list[str]:
    """PNG pictures of a FetchStack reset and of the tower the scripted demonstrator builds from it."""
    import gymnasium as gym
    from PIL import Image
    import fetch_stack  # noqa: F401  (registers FetchStack1-v0 ... FetchStack6-v0)
    env = gym.make(f"FetchStack{n_blocks}-v0", render_mode="rgb_array")
    obs, _ = env.reset(seed=seed)
    os.makedirs(out_dir, exist_ok=True)
    paths = [os.path.join(out_dir, f"fetch_stack{n_blocks}_{name}.png") for name in ("reset", "tower")]
    Image.fromarray(env.render()).save(paths[0])
    for _ in range(env.spec.max_episode_steps):
        obs, _, _, _, info = env.step(stack_policy(obs))
    Image.fromarray(env.render()).save(paths[1])
    env.close()
    return paths


def demonstrator_video(args) -> int:
    """`--video FILE`: the scripted demonstrator (with the imperfections asked for) on video."""
    import video
    if os.path.splitext(args.video)[1].lower() not in (".mp4", ".gif"):
        raise errors.UsageError(f"--video writes .mp4 or .gif, not {args.video}")
    if os.path.exists(args.video) and not args.force:
        raise errors.UsageError(f"{args.video} exists; pass --force to overwrite it")
    runlog.check_writable(args.video, "video")
    gid = envs.env_id(args.env)
    if gid not in DEMONSTRATORS:
        raise errors.UsageError(f"no scripted demonstrator for {gid}; there is one for {', '.join(DEMONSTRATORS)}")
    video.use_offscreen_gl()
    env = envs.make_env(oe.Config(env=gid, demos="none"), render_size=video.SIZE)
    imperfect = Imperfections(args.noise, args.slowdown, args.detour, args.success_rate)
    rng = np.random.default_rng(args.seed)

    def new_policy():       # an ImperfectDemonstrator keeps its episode's detour and give-up step
        return ImperfectDemonstrator(DEMONSTRATORS[gid], imperfect, rng, env.spec.max_episode_steps) \
            if imperfect.any() else DEMONSTRATORS[gid]
    frames, successes = video.record_episodes(env, new_policy, args.episodes, args.seed)
    runlog.write_atomically(args.video, lambda tmp: video.write(tmp, frames), "video")
    print(f"{gid}: demonstrator video, {len(successes)} episodes, {sum(successes)} successful -> {args.video}")
    return 0


RECORDED_EPISODES = 100        # the paper's number of demonstrations
MAX_EPISODES = 100_000         # each episode's arrays are held in memory until the file is written
MAX_ATTEMPTS_PER_EPISODE = 50  # a demonstrator that succeeds in fewer than 1 in 50 is stopped, not left looping
MAX_SEED = 2**32 - 1           # as oe.py's --seed (cli.AT_MOST)
VIDEO_EPISODES = 2             # a video of 100 would take minutes to render and megabytes to store


def check_demo_flags(args):
    """Every numeric flag finite and in its range, in every mode, or a one-line UsageError naming it."""
    for name in ("noise", "slowdown", "detour", "success_rate", "perturb"):
        if not math.isfinite(getattr(args, name)):
            raise errors.UsageError(f"--{name.replace('_', '-')} must be a finite number, got {getattr(args, name)}")
    if not 1 <= args.episodes <= MAX_EPISODES:
        raise errors.UsageError(f"--episodes must be in [1, {MAX_EPISODES:,}], got {args.episodes}")
    if not 0 <= args.seed <= MAX_SEED:
        raise errors.UsageError(f"--seed must be in [0, {MAX_SEED:,}], got {args.seed}")
    if args.noise < 0 or args.perturb < 0 or args.slowdown < 1 or args.detour < 0 or not 0 <= args.success_rate <= 1:
        raise errors.UsageError("--noise, --perturb and --detour must be >= 0, --slowdown >= 1, --success-rate in [0, 1]")


def main(argv=None) -> int:
    p = OneLineParser(description="Write scripted demonstrations to a file.")
    p.add_argument("--env", default="FetchPickAndPlace", help="FetchPickAndPlace, FetchPush or FetchStack1 ... 6")
    p.add_argument("--episodes", type=int, help="episodes to keep (successful ones unless --keep-failures or "
                   f"--success-rate < 1; default {RECORDED_EPISODES}), or to render with --video (default {VIDEO_EPISODES})")
    imp = Imperfections()
    p.add_argument("--noise", type=float, default=imp.noise, help="std of Gaussian noise on every action")
    p.add_argument("--slowdown", type=float, default=imp.slowdown, help="move this many times slower (>= 1)")
    p.add_argument("--detour", type=float, default=imp.detour, help="first fly to a random point this far (m)")
    p.add_argument("--success-rate", type=float, default=imp.success_rate,
                   help="give up in a fraction 1 - this of the episodes; failures are kept")
    p.add_argument("--perturb", type=float, default=0.0, help="DART (beyond the paper): execute the demonstrator's "
                   "action plus Gaussian noise of this std, record its own action")
    p.add_argument("--keep-failures", action="store_true", help="keep failed episodes too")
    p.add_argument("--seed", type=int, default=DEMO_SEED, help="seed of the first episode's reset")
    p.add_argument("--out", help="the .npz file to write (never overwritten)")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    p.add_argument("--video", metavar="FILE", help="instead, render --episodes episodes of the (imperfect) "
                   "demonstrator to an .mp4 or .gif (border green on success, red on failure)")
    p.add_argument("--pictures", metavar="DIR", help="instead, PNGs of a FetchStack reset and of the demonstrator's "
                   "tower (seed 0 unless --seed)")
    p.add_argument("--to-minari", metavar="NAME", help="write the demonstrations as the local Minari dataset NAME "
                   "(train from it with oe.py --demos minari:NAME); with --out, the .npz too")
    p.add_argument("--from", dest="source", metavar="FILE", help="with --to-minari: convert this demo file "
                   "instead of recording")
    p.add_argument("--describe", metavar="FILE", help="instead, print a demo file's success rate and median "
                   "steps to success (for --env)")
    args = p.parse_args(argv)
    if args.episodes is None:
        args.episodes = VIDEO_EPISODES if args.video else RECORDED_EPISODES
    check_demo_flags(args)
    if args.describe and (args.out or args.to_minari or args.video):
        raise oe.UsageError("--describe only reads a demo file; it writes nothing, so --out, --to-minari and --video "
                            "cannot go with it")
    if args.describe:
        env = envs.make_env(oe.Config(env=args.env, demos="none"))
        success, first = [], []     # a chunk of the file at a time (demo_file.chunks): memory stays one chunk's
        for d in demo_file.chunks(args.describe, envs.env_id(args.env), envs.env_dims(env)):
            success.append(d.success)
            first.append(first_success_steps(d, envs.goal_reward_fn(env)))
        summary = runlog.summarise_episodes(np.concatenate(success), np.concatenate(first))
        print(f"{args.describe}: " + runlog.success_text(summary))
        return 0
    if args.video:
        return demonstrator_video(args)
    if args.pictures:
        import video
        video.use_offscreen_gl()
        blocks = int(envs.env_id(args.env)[len("FetchStack")]) if envs.env_id(args.env).startswith("FetchStack") else 0
        if not blocks:
            raise errors.UsageError("--pictures draws a FetchStack reset and tower: give --env FetchStack1 ... FetchStack6")
        print("\n".join(stack_pictures(blocks, args.pictures, args.seed if args.seed != DEMO_SEED else 0)))
        return 0
    gid = envs.env_id(args.env)
    if args.to_minari:
        demo_file.new_minari_path(args.to_minari)      # refuse an existing name before any recording
    if args.source:
        if not args.to_minari:
            raise errors.UsageError("--from FILE converts a demo file: give --to-minari NAME")
        counted = []
        parts = demo_file.chunks(args.source, gid, envs.env_dims(envs.make_env(oe.Config(env=gid, demos="none"))))
        path = to_minari(args.to_minari, gid, (counted.append(len(d.u)) or d for d in parts))
        print(f"{gid}: {sum(counted)} demonstrations of {args.source} -> Minari dataset {args.to_minari} ({path})")
        return 0
    if not args.out and not args.to_minari:
        raise errors.UsageError("--out FILE or --to-minari NAME is required (or --describe FILE or --video FILE)")
    if args.out and os.path.exists(args.out) and not args.force:
        raise errors.UsageError(f"{args.out} exists; pass --force to overwrite it")
    if args.out:
        runlog.check_writable(args.out, "demo file")          # before minutes of recording
    imperfect = Imperfections(args.noise, args.slowdown, args.detour, args.success_rate)
    arrays, meta = record(gid, args.episodes, args.seed, keep_failures=args.keep_failures or args.success_rate < 1,
                          imperfect=imperfect, perturb=args.perturb)
    written = []
    if args.out:
        save(args.out, arrays, meta)
        written.append(args.out)
    if args.to_minari:
        d = Demos(arrays["obs"], arrays["achieved_goal"], arrays["desired_goal"], arrays["actions"], arrays["success"],
                  {k: arrays[k] for k in STATE_KEYS}, meta)
        written.append(f"Minari dataset {args.to_minari} ({to_minari(args.to_minari, gid, d)})")
    print(f"{gid}: demonstrator success {meta['demonstrator_success_rate']:.3f} "
          f"({args.episodes} of {meta['attempts']} episodes kept) -> {', '.join(written)}")
    return 0


if __name__ == "__main__":
    import cli   # the command-line wrapper: bad input as one line (cli imports this file, never the reverse)
    sys.exit(cli.cli(main))
