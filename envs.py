"""The environments under their short names: BitFlip, the Gymnasium-Robotics Fetch tasks and FetchStack1-6,
built from a config's env fields, with the sizes and the reward bound the learner is built from.
oe.py imports it (section 2 of the method); it imports only the envs and errors of ours."""
from __future__ import annotations

import contextlib
import io
import sys

import gymnasium as gym
import numpy as np

from errors import UsageError


ENV_IDS = {"BitFlip": "BitFlip-v0", "FetchReach": "FetchReach-v4", "FetchPush": "FetchPush-v4",
           "FetchSlide": "FetchSlide-v4", "FetchPickAndPlace": "FetchPickAndPlace-v4",
           "FetchStack": "FetchStack2-v0", **{f"FetchStack{n}": f"FetchStack{n}-v0" for n in range(1, 7)}}


def env_id(name: str) -> str:
    if name in ENV_IDS:
        return ENV_IDS[name]
    if name in ENV_IDS.values():
        return name
    raise UsageError(f"unknown env {name!r}; choose one of {', '.join(ENV_IDS)}")


def make_env(cfg, render_size: int | None = None) -> gym.Env:
    """The env of cfg (an oe.Config: its env, n_bits, discrete_bitflip and reward fields); with render_size,
    rendering rgb_array frames of that width and height (videos)."""
    gid = env_id(cfg.env)
    if gid == "BitFlip-v0":
        if render_size:
            raise UsageError("BitFlip has no picture to render; --video needs a Fetch or FetchStack env")
        import bitflip  # noqa: F401  (registers BitFlip-v0)
        return gym.make(gid, n_bits=cfg.n_bits, discrete=cfg.discrete_bitflip, max_episode_steps=cfg.n_bits)
    render = {"render_mode": "rgb_array", "width": render_size, "height": render_size} if render_size else {}
    report_mujoco_warnings_once()
    if gid.startswith("FetchStack"):
        import fetch_stack  # noqa: F401  (registers FetchStack1-v0 ... FetchStack6-v0)
        return gym.make(gid, reward_type=cfg.reward, **render)
    with contextlib.redirect_stderr(io.StringIO()):     # its import prints a notice about Adroit envs
        import gymnasium_robotics
    gym.register_envs(gymnasium_robotics)
    return consistent_observations(gym.make(gid, **render))


MUJOCO_WARNINGS_SEEN: set = set()      # the kinds reported so far: MuJoCo's handler is one for the process


def report_mujoco_warning(message: str):
    """A MuJoCo warning (a NaN action from a diverged policy, an unstable simulation) on stderr, each kind
    once, instead of MuJoCo's default, which also appends every one to MUJOCO_LOG.TXT in the working
    directory."""
    kind = message.split(" Time = ")[0].strip()
    if kind not in MUJOCO_WARNINGS_SEEN:
        MUJOCO_WARNINGS_SEEN.add(kind)
        print(f"warning: MuJoCo: {kind}", file=sys.stderr, flush=True)


def report_mujoco_warnings_once():
    import mujoco
    if mujoco.get_mju_user_warning() is not report_mujoco_warning:
        mujoco.set_mju_user_warning(report_mujoco_warning)


def consistent_observations(env: gym.Env) -> gym.Env:
    """Make a Fetch env observe the state it is in: mj_step leaves body positions a substep behind qpos;
    Reach, Push and Slide call mj_forward after stepping, FetchPickAndPlace does not, so a reset to a
    demo state (IV-D) could not reproduce its recorded observation. One mj_forward per step fixes it."""
    import mujoco
    u = env.unwrapped
    if not u.block_gripper:
        u._step_callback = lambda: mujoco.mj_forward(u.model, u.data)
    return env


SPARSE_MIN_REWARD = -1.0    # the Fetch tasks' and bit-flipping's rewards are in {-1, 0}


def min_reward(env: gym.Env) -> float:
    """r_min, the most negative reward of one step: FetchStack says it (-N with its step reward);
    every other env here has sparse rewards in {-1, 0}."""
    return float(getattr(env.unwrapped, "min_reward", SPARSE_MIN_REWARD))


def achieved_goal_in_observation(env: gym.Env) -> slice:
    """Where the observation holds the achieved goal (the objects' positions in the Fetch tasks, the
    gripper's in FetchReach, every bit in BitFlip; --goal-relative reads it there): the first run of o
    equal to ag on a reset. The env is reset, so pass one that nothing else steps."""
    obs, _ = env.reset(seed=0)
    o, ag = obs["observation"], obs["achieved_goal"]
    for start in range(len(o) - len(ag) + 1):
        if np.array_equal(o[start:start + len(ag)], ag):
            return slice(start, start + len(ag))
    raise UsageError(f"--goal-relative: the observation of {env.spec.id} does not hold its achieved goal")


def env_dims(env: gym.Env) -> dict:
    """Sizes of o, g and the stored action u, and the horizon T; a discrete action is stored as its
    index (u = 1) and the env's number of actions is n_actions (the DQN branch, DQNAgent)."""
    obs, act = env.observation_space, env.action_space
    dims = dict(o=obs["observation"].shape[0], g=obs["desired_goal"].shape[0], T=env.spec.max_episode_steps)
    if isinstance(act, gym.spaces.Discrete):
        return {**dims, "u": 1, "n_actions": int(act.n)}
    return {**dims, "u": act.shape[0]}


def goal_reward_fn(env: gym.Env):
    """The env's own vectorised r(achieved_goal, desired_goal), with which HER recomputes the reward of
    every relabelled goal."""
    compute = env.unwrapped.compute_reward
    return lambda ag, g: compute(ag, g, None)
