"""Scripted demonstrators for the Fetch tasks, and the demonstration files `oe.py` learns from.

The paper's demonstrations came from people in virtual reality; here they come from scripted
policies that read only the observation (never the simulator), as a person reads the scene.

    python demos.py --env FetchPickAndPlace --episodes 100 --out demos/pick.npz
    python demos.py --env FetchPickAndPlace --describe demos/pick.npz    # success, steps to success

File format (numpy .npz, every entry a plain array, loadable with allow_pickle=False):
    obs            (E, T+1, |o|)  float32   observation["observation"] at t = 0..T
    achieved_goal  (E, T+1, |g|)  float32
    desired_goal   (E, T,   |g|)  float32   the goal in force at each step
    actions        (E, T,   |a|)  float32
    success        (E,)           bool      is_success at the last step
    qpos           (E, T+1, nq)   float64   simulator state at every step, which resets need:
    qvel           (E, T+1, nv)   float64     joint positions and velocities,
    mocap_pos      (E, T+1, m, 3) float64     and the pose of the m mocap bodies
    mocap_quat     (E, T+1, m, 4) float64     (the goal is desired_goal)
    meta           ()             str       JSON: env_id, horizon, demonstrator, seed, attempts,
                                            demonstrator success rate, package versions
OpenAI baselines HER demo files (`obs`, `acs`, `info`: arrays of per-step dicts) are imported too;
they hold no simulator state, so resets to demo states are refused for them.
"""
from __future__ import annotations

import argparse
import codecs
import dataclasses
import json
import os
import pickle
import sys
import zipfile
from dataclasses import dataclass

import mujoco
import numpy as np

import cli
import oe

DEMO_SEED = 2018                  # the cached demos of `--demos auto` are always made from this seed
CACHE_DIR = "demos"
ACTION_LIMIT = 1.0                # every env here acts in [-1, 1]^|A|, the range of the actor's tanh
ACTION_TOLERANCE = 1e-3           # demo actions may overshoot that by float rounding, not by more
STATE_KEYS = ("qpos", "qvel", "mocap_pos", "mocap_quat")
ARRAY_KEYS = ("obs", "achieved_goal", "desired_goal", "actions", "success")

# ----------------------------------------------------------------------------------------------
# Scripted demonstrators. Observation layout of the Fetch tasks with an object (25 numbers):
# grip_pos 0:3, object_pos 3:6, object_rel_pos 6:9, gripper_state 9:11, object_rot 11:14,
# object_velp 14:17, object_velr 17:20, grip_velp 20:23, gripper_vel 23:25.
# ----------------------------------------------------------------------------------------------

GAIN = 10.0                 # action per metre of error: a full action moves the gripper 5 cm
OPEN, CLOSE = 1.0, -1.0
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


def has_demonstrator(gid: str) -> bool:
    return gid in DEMONSTRATORS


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
            return np.array([0.0, 0.0, 0.0, OPEN], np.float32)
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
# Simulator state: read at every demo step, written by resets to demo states (Section IV-D)
# ----------------------------------------------------------------------------------------------


def get_sim_state(env) -> dict:
    d = env.unwrapped.data
    return {"qpos": d.qpos.copy(), "qvel": d.qvel.copy(), "mocap_pos": d.mocap_pos.copy(),
            "mocap_quat": d.mocap_quat.copy()}


def set_sim_state(env, state: dict, goal: np.ndarray) -> dict:
    """Put the simulator in `state` with `goal` as the goal, and return the observation there."""
    u = env.unwrapped
    for k in STATE_KEYS:
        getattr(u.data, k)[:] = state[k]
    u.goal = np.array(goal, dtype=np.float64)
    mujoco.mj_forward(u.model, u.data)
    return u._get_obs()


# ----------------------------------------------------------------------------------------------
# Recording and files
# ----------------------------------------------------------------------------------------------


def record(gid: str, episodes: int, seed: int, keep_failures: bool = False,
           imperfect: Imperfections | None = None) -> tuple[dict, dict]:
    """Run the demonstrator until `episodes` successful episodes (all attempts if keep_failures)."""
    imperfect = imperfect or Imperfections()
    if gid not in DEMONSTRATORS:
        raise oe.UsageError(f"no scripted demonstrator for {gid}; there is one for {', '.join(DEMONSTRATORS)}")
    env = oe.make_env(oe.Config(env=gid, demos="none"))
    T = env.spec.max_episode_steps
    rng = np.random.default_rng(seed)                # the imperfections' own randomness
    rows = {k: [] for k in ARRAY_KEYS + STATE_KEYS}
    attempts, successes = 0, 0
    while len(rows["success"]) < episodes:
        obs, _ = env.reset(seed=seed + attempts)
        policy = ImperfectDemonstrator(DEMONSTRATORS[gid], imperfect, rng, T) if imperfect.any() else DEMONSTRATORS[gid]
        ep = {k: [] for k in ARRAY_KEYS + STATE_KEYS}
        for t in range(T + 1):
            ep["obs"].append(obs["observation"])
            ep["achieved_goal"].append(obs["achieved_goal"])
            for k, v in get_sim_state(env).items():
                ep[k].append(v)
            if t == T:
                break
            action = policy(obs)
            ep["desired_goal"].append(obs["desired_goal"])
            ep["actions"].append(action)
            obs, _, _, _, info = env.step(action)
        attempts += 1
        success = bool(info["is_success"])
        successes += success
        if success or keep_failures:
            for k in ARRAY_KEYS + STATE_KEYS:
                rows[k].append(success if k == "success" else np.array(ep[k]))
    arrays = {k: np.array(v, dtype=np.float64 if k in STATE_KEYS else (bool if k == "success" else np.float32))
              for k, v in rows.items()}
    meta = {"env_id": gid, "horizon": T, "demonstrator": DEMONSTRATORS[gid].__name__, "seed": seed,
            "attempts": attempts, "kept_failures": keep_failures, "imperfections": dataclasses.asdict(imperfect),
            "demonstrator_success_rate": successes / attempts, "versions": _versions()}
    return arrays, meta


def _versions() -> dict:
    import gymnasium
    import gymnasium_robotics
    return {"mujoco": mujoco.__version__, "gymnasium": gymnasium.__version__,
            "gymnasium_robotics": gymnasium_robotics.__version__, "numpy": np.__version__}


def save(path: str, arrays: dict, meta: dict):
    """Atomic write: a tmp file renamed into place, so concurrent runs never see half a file."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    tmp = f"{path}.{os.getpid()}.tmp.npz"
    np.savez_compressed(tmp, meta=np.array(json.dumps(meta)), **arrays)
    os.replace(tmp, path)


@dataclass
class Demos:
    """Demonstration episodes in the replay buffer's layout, plus the simulator states for resets."""
    o: np.ndarray            # (E, T+1, |o|)
    ag: np.ndarray           # (E, T+1, |g|)
    g: np.ndarray            # (E, T, |g|)
    u: np.ndarray            # (E, T, |a|)
    success: np.ndarray      # (E,)
    states: dict | None      # STATE_KEYS -> (E, T+1, ...), None for baselines files
    meta: dict

    def shard(self, rank: int, world: int) -> "Demos":
        """Worker `rank` of `world` keeps demonstrations rank, rank + world, ... (all of them in one process)."""
        if world == 1:
            return self
        if len(self.u) < world:
            raise oe.UsageError(f"{len(self.u)} demonstrations cannot be split across {world} workers")
        return self.subset(slice(rank, None, world))

    def subset(self, episodes) -> "Demos":
        """The demonstrations selected by `episodes` (a slice or index array)."""
        return Demos(self.o[episodes], self.ag[episodes], self.g[episodes], self.u[episodes], self.success[episodes],
                     None if self.states is None else {k: v[episodes] for k, v in self.states.items()}, self.meta)

    def state_at(self, episode: int, t: int) -> dict:
        if self.states is None:
            raise oe.UsageError("these demonstrations carry no simulator states, so resets to demo states "
                                "are impossible; pass --no-resets")
        return {k: v[episode, t] for k, v in self.states.items()}


def load(path: str, gid: str, dims: dict) -> Demos:
    """Read and check a demo file (ours or OpenAI baselines'); every problem is a one-line UsageError."""
    if not os.path.isfile(path):
        raise oe.UsageError(f"no demo file at {path}")
    if not zipfile.is_zipfile(path):
        raise oe.UsageError(f"cannot read demo file {path}: not an .npz archive")
    try:
        with np.load(path, allow_pickle=False) as f:
            data = {k: f[k] for k in f.files}
    except ValueError as e:
        if "allow_pickle" not in str(e):
            raise oe.UsageError(f"cannot read demo file {path}: {e}") from None
        data = _load_baselines(path)
    except Exception as e:
        raise oe.UsageError(f"cannot read demo file {path}: {type(e).__name__}: {e}") from None
    try:
        return _checked(data, path, gid, dims)
    except oe.UsageError:
        raise
    except Exception as e:      # whatever a damaged file gets past the checks still ends in one line
        raise oe.UsageError(f"demo file {path} is malformed: {type(e).__name__}: {e}".splitlines()[0]) from None


def _checked(data: dict, path: str, gid: str, dims: dict) -> Demos:
    """The arrays of a demo file as Demos, once they fit the env: keys, shapes, numbers, action range."""
    missing = [k for k in ARRAY_KEYS + ("meta",) if k not in data]
    if missing:
        raise oe.UsageError(f"demo file {path} lacks {', '.join(repr(k) for k in missing)}")
    try:
        meta = json.loads(str(data["meta"]))
        assert isinstance(meta, dict)
    except (ValueError, AssertionError):
        raise oe.UsageError(f"demo file {path}: its meta entry is not a JSON object") from None
    for k in ARRAY_KEYS + tuple(k for k in STATE_KEYS if k in data):
        if data[k].dtype.kind not in "biuf":
            raise oe.UsageError(f"demo file {path}: {k} holds {data[k].dtype} values, not numbers")
    if data["success"].ndim != 1:
        raise oe.UsageError(f"demo file {path}: success has shape {data['success'].shape}, not (episodes,)")
    if meta.get("env_id", gid) != gid:
        raise oe.UsageError(f"demo file {path} was made on {meta['env_id']}, not {gid}")
    T, E = dims["T"], len(data["success"])
    steps = data["actions"].shape[1] if data["actions"].ndim == 3 else None
    if steps is not None and steps != T:
        raise oe.UsageError(f"demo file {path}: its episodes have {steps} steps, {gid}'s horizon is {T}; "
                            f"demonstrations must be whole episodes of the env they are used on")
    expected = {"obs": (E, T + 1, dims["o"]), "achieved_goal": (E, T + 1, dims["g"]),
                "desired_goal": (E, T, dims["g"]), "actions": (E, T, dims["u"]), "success": (E,)}
    has_states = all(k in data for k in STATE_KEYS)
    if has_states:
        expected.update({k: (E, T + 1) + data[k].shape[2:] for k in STATE_KEYS})
    for k, shape in expected.items():
        if data[k].shape != shape:
            raise oe.UsageError(f"demo file {path}: {k} has shape {data[k].shape}, {gid} needs {shape} "
                                f"(episodes, steps, dims)")
        if data[k].dtype.kind == "f" and not np.isfinite(data[k]).all():
            raise oe.UsageError(f"demo file {path}: {k} contains NaN or infinite values")
    outside = np.abs(data["actions"]) > ACTION_LIMIT + ACTION_TOLERANCE
    if outside.any():
        raise oe.UsageError(f"demo file {path}: {int(outside.any(-1).sum())} actions lie outside the action space "
                            f"[-{ACTION_LIMIT:g}, {ACTION_LIMIT:g}] (largest |a| = {np.abs(data['actions']).max():.3g}); "
                            f"the actor's tanh cannot reach them, so the BC loss could never fall")
    states = {k: data[k] for k in STATE_KEYS} if has_states else None
    return Demos(data["obs"].astype(np.float32), data["achieved_goal"].astype(np.float32),
                 data["desired_goal"].astype(np.float32), data["actions"].astype(np.float32),
                 data["success"].astype(bool), states, meta)


# What a pickled numpy object array of plain values needs, and nothing more: numpy's array and scalar
# reconstruction and dtypes (under numpy 2's and numpy 1's module names), and the bytes codec that
# pickle protocol 2 uses for raw buffers. dict, list, tuple, str, numbers and bools need no global.
SAFE_PICKLE_GLOBALS = {
    **{(m, name): getattr(np._core.multiarray, name) for m in ("numpy._core.multiarray", "numpy.core.multiarray")
       for name in ("_reconstruct", "scalar")},
    ("numpy", "ndarray"): np.ndarray, ("numpy", "dtype"): np.dtype,
    **{(m, "dtype"): np.dtype for m in ("numpy._core.multiarray", "numpy.core.multiarray")},
    ("_codecs", "encode"): codecs.encode,
}


class RefusedPickle(Exception):
    """A pickle asked for a global that is not in SAFE_PICKLE_GLOBALS."""


class SafeUnpickler(pickle.Unpickler):
    """Unpickles numpy arrays of plain values; any other global (os.system, eval, a class) is
    refused before it is looked up, so no code in the file can run."""

    def find_class(self, module: str, name: str):
        if (module, name) not in SAFE_PICKLE_GLOBALS:
            raise RefusedPickle(f"{module}.{name}")
        return SAFE_PICKLE_GLOBALS[module, name]


def _read_npz_safely(path: str) -> dict:
    """Every array of an .npz archive; object arrays are unpickled by SafeUnpickler only."""
    arrays = {}
    with zipfile.ZipFile(path) as archive:
        for member in archive.namelist():
            key = member[:-4] if member.endswith(".npy") else member
            with archive.open(member) as fp:
                version = np.lib.format.read_magic(fp)
                read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
                    np.lib.format.read_array_header_2_0
                shape, fortran, dtype = read_header(fp)
                if not dtype.hasobject:
                    fp.close()
                    with archive.open(member) as fp2:
                        arrays[key] = np.lib.format.read_array(fp2, allow_pickle=False)
                    continue
                array = SafeUnpickler(fp).load()
            if not isinstance(array, np.ndarray) or array.shape != shape:
                raise ValueError(f"{key} does not unpickle to an array of shape {shape}")
            arrays[key] = array
    return arrays


def _load_baselines(path: str) -> dict:
    """OpenAI baselines HER demos: obs (E, T+1) of dicts, acs (E, T, |a|), info (E, T) of dicts.
    These are pickled object arrays, read with SafeUnpickler: plain values only, never code."""
    try:
        f = _read_npz_safely(path)
    except RefusedPickle as e:
        raise oe.UsageError(f"demo file {path} holds a pickle that asks for {e}, which is not plain data; "
                            f"refused (nothing in it was run)") from None
    except Exception as e:
        raise oe.UsageError(f"cannot read demo file {path}: {type(e).__name__}: {e}".splitlines()[0]) from None
    if not {"obs", "acs", "info"} <= set(f):
        raise oe.UsageError(f"demo file {path} holds pickled objects but is not a baselines HER demo "
                            f"file (obs, acs, info)")
    obs, acs, info = f["obs"], f["acs"], f["info"]
    try:
        return {"obs": np.array([[s["observation"] for s in ep] for ep in obs], np.float32),
                "achieved_goal": np.array([[s["achieved_goal"] for s in ep] for ep in obs], np.float32),
                "desired_goal": np.array([[s["desired_goal"] for s in ep[:-1]] for ep in obs], np.float32),
                "actions": np.array(acs, np.float32),
                "success": np.array([bool(np.asarray(ep[-1]["is_success"]).item()) for ep in info]),
                "meta": np.array(json.dumps({"format": "openai-baselines-her"}))}
    except Exception as e:
        raise oe.UsageError(f"demo file {path}: malformed baselines demo ({type(e).__name__}: {e})"
                            .splitlines()[0]) from None


def first_success_steps(demos: Demos, reward_fn) -> np.ndarray:
    """(E,) the step after which each demonstration first met its goal (nan if never): what
    `oe.py --play` measures of a policy, so that policy and demonstrator compare (Section VI)."""
    met = reward_fn(demos.ag[:, 1:], demos.g) == 0                       # (E, T): goal met after step t
    return np.where(met.any(axis=1), met.argmax(axis=1) + 1.0, np.nan)


def cache_path(gid: str, episodes: int) -> str:
    return os.path.join(CACHE_DIR, f"{gid}-{episodes}-seed{DEMO_SEED}.npz")


def load_for_run(cfg: oe.Config, env, dims: dict) -> Demos:
    """The demos of a run: cfg.demos, or for 'auto' the cached scripted demos (made on first use)."""
    gid = oe.env_id(cfg.env)
    path = cfg.demos
    if path == "auto":
        path = cache_path(gid, cfg.n_demos)
        if not os.path.isfile(path):
            print(f"making {cfg.n_demos} scripted demonstrations for {gid} -> {path}", flush=True)
            save(path, *record(gid, cfg.n_demos, DEMO_SEED))
    demos = load(path, gid, dims)
    if len(demos.u) < cfg.n_demos:
        raise oe.UsageError(f"--n-demos {cfg.n_demos}, but {path} holds only {len(demos.u)} demonstrations")
    if cfg.resets and demos.states is None:
        demos.state_at(0, 0)            # raises the one-line refusal
    return demos.subset(slice(0, cfg.n_demos))


def demonstrator_video(args) -> int:
    """`--video FILE`: the scripted demonstrator (with the imperfections asked for) on video."""
    import video
    if os.path.splitext(args.video)[1].lower() not in (".mp4", ".gif"):
        raise oe.UsageError(f"--video writes .mp4 or .gif, not {args.video}")
    if os.path.exists(args.video) and not args.force:
        raise oe.UsageError(f"{args.video} exists; pass --force to overwrite it")
    gid = oe.env_id(args.env)
    if gid not in DEMONSTRATORS:
        raise oe.UsageError(f"no scripted demonstrator for {gid}; there is one for {', '.join(DEMONSTRATORS)}")
    video.use_offscreen_gl()
    env = oe.make_env(oe.Config(env=gid, demos="none"), render_size=video.SIZE)
    imperfect = Imperfections(args.noise, args.slowdown, args.detour, args.success_rate)
    rng = np.random.default_rng(args.seed)

    def new_policy():       # an ImperfectDemonstrator keeps its episode's detour and give-up step
        return ImperfectDemonstrator(DEMONSTRATORS[gid], imperfect, rng, env.spec.max_episode_steps) \
            if imperfect.any() else DEMONSTRATORS[gid]
    frames, successes = video.record_episodes(env, new_policy, args.episodes, args.seed)
    video.write(args.video, frames)
    print(f"{gid}: demonstrator video, {len(successes)} episodes, {sum(successes)} successful -> {args.video}")
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description="Write scripted demonstrations to a file.")
    p.add_argument("--env", default="FetchPickAndPlace", help="FetchPickAndPlace, FetchPush or FetchStack1 ... 6")
    p.add_argument("--episodes", type=int, default=100, help="episodes to keep (successful ones unless "
                   "--keep-failures or --success-rate < 1)")
    imp = Imperfections()
    p.add_argument("--noise", type=float, default=imp.noise, help="std of Gaussian noise on every action")
    p.add_argument("--slowdown", type=float, default=imp.slowdown, help="move this many times slower (>= 1)")
    p.add_argument("--detour", type=float, default=imp.detour, help="first fly to a random point this far (m)")
    p.add_argument("--success-rate", type=float, default=imp.success_rate,
                   help="give up in a fraction 1 - this of the episodes; failures are kept")
    p.add_argument("--keep-failures", action="store_true", help="keep failed episodes too")
    p.add_argument("--seed", type=int, default=DEMO_SEED, help="seed of the first episode's reset")
    p.add_argument("--out", help="the .npz file to write (never overwritten)")
    p.add_argument("--force", action="store_true", help="overwrite --out if it exists")
    p.add_argument("--video", metavar="FILE", help="instead, render --episodes episodes of the (imperfect) "
                   "demonstrator to an .mp4 or .gif (border green on success, red on failure)")
    p.add_argument("--describe", metavar="FILE", help="instead, print a demo file's success rate and median "
                   "steps to success (for --env)")
    args = p.parse_args(argv)
    if args.describe:
        env = oe.make_env(oe.Config(env=args.env, demos="none"))
        d = load(args.describe, oe.env_id(args.env), oe.env_dims(env))
        summary = oe.summarise_episodes(d.success, first_success_steps(d, oe.goal_reward_fn(env)))
        print(f"{args.describe}: " + cli.success_text(summary))
        return 0
    if args.video:
        return demonstrator_video(args)
    if not args.out:
        raise oe.UsageError("--out FILE is required (or --describe FILE or --video FILE)")
    if args.episodes < 1:
        raise oe.UsageError("--episodes must be at least 1")
    if os.path.exists(args.out) and not args.force:
        raise oe.UsageError(f"{args.out} exists; pass --force to overwrite it")
    if args.noise < 0 or args.slowdown < 1 or args.detour < 0 or not 0 <= args.success_rate <= 1:
        raise oe.UsageError("--noise and --detour must be >= 0, --slowdown >= 1, --success-rate in [0, 1]")
    gid = oe.env_id(args.env)
    imperfect = Imperfections(args.noise, args.slowdown, args.detour, args.success_rate)
    arrays, meta = record(gid, args.episodes, args.seed, keep_failures=args.keep_failures or args.success_rate < 1,
                          imperfect=imperfect)
    save(args.out, arrays, meta)
    print(f"{gid}: demonstrator success {meta['demonstrator_success_rate']:.3f} "
          f"({args.episodes} of {meta['attempts']} episodes kept) -> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(cli.cli(main))
