"""Overcoming Exploration in Reinforcement Learning with Demonstrations, in one file.

Nair, McGrew, Andrychowicz, Zaremba, Abbeel, ICRA 2018 (arXiv 1709.10089), built on
DDPG (Lillicrap et al. 2016) and Hindsight Experience Replay (Andrychowicz et al. 2017, arXiv 1707.01495).

The file reads in the order of the paper:
  1. Config: every hyperparameter, named by its symbol in the paper.
  2. Environments: BitFlip, the Gymnasium-Robotics Fetch tasks and FetchStack, under short names.
  3. Networks: actor pi(s, g) and critic Q(s, g, a) (DDPG, multi-goal as in UVFA).
  4. Normaliser of observations and goals.
  5. Replay buffer R of whole episodes; HER relabels goals when a minibatch is sampled.
  6. Demonstrations (Section IV-A): a second buffer R_D and the mixed minibatch of N rows, N_D from R_D.
  7. Losses: the critic's Bellman error, the actor's -J, the BC loss (IV-B), the Q-filter (IV-C).
  8. The update step and the target networks.
  9. Rollouts, with resets to demonstration states (IV-D), and the deterministic evaluation.
 10. The training loop (epochs / cycles / episodes / optimisation steps, as in HER), logging, checkpoints.
 11. Command line: in cli.py (one flag per Config field, their checks, --resume, --play); the
     data-parallel plumbing (torchrun workers) is in distributed.py, checkpoint and log I/O in runlog.py.

Equations, in the paper's notation (s includes the goal g):
  critic  y = r + gamma * Q'(s', pi'(s')),  clipped to [r_min/(1-gamma), 0];  L_Q = mean (Q(s,a) - y)^2
  actor   lambda1 * grad J  -  lambda2 * grad L_BC,   J = E[Q(s, pi(s))]                   (Section IV-B)
          L_BC = sum_{i=1..N_D} || pi(s_i) - a_i ||^2 * 1[Q(s_i, a_i) > Q(s_i, pi(s_i))]    (IV-B, IV-C)
  resets  with probability reset_prob a training episode starts in a state s_i of a demonstration,
          with that demonstration's final achieved goal as its goal                          (IV-D)

Deviations from the paper and the choices it leaves open (target clipping, the normaliser, L_BC as a
sum with lambda2 = 1/N_D, HER on demo rows, reset_prob = 0.25, scripted demonstrators, DQN for the
discrete bit-flipping toy) are listed, with their reasons, in the README; each is cited where it is coded.

Run:  python oe.py                                  (the paper's method on FetchPickAndPlace)
      python oe.py --env FetchPickAndPlace --demos none      (HER alone)
      python oe.py --env BitFlip --n-bits 15 --hidden 256 --layers 1 --epochs 12   (DQN + HER on the toy)
"""
from __future__ import annotations

import contextlib
import copy
import csv
import dataclasses
import io
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn

import demo_file
from runlog import (  # noqa: F401  (checkpoints, logs and errors: cli.py and the tests use them as oe.*)
    CHECKPOINT, CHECKPOINT_FORMAT, check_writable, DEMO_FIELDS, LOG_FIELDS, TIMING_FIELDS, TrainingFault, UsageError, _progress,
    check_finite, epoch_summary, load_checkpoint, log_tensorboard, save_checkpoint, success_text,
    tensorboard_writer, write_atomically)
from distributed import allreduce_grads, allreduce_sum, barrier, broadcast_parameters, gather_to_first, world

# ----------------------------------------------------------------------------------------------
# 1. Config
# ----------------------------------------------------------------------------------------------


def F(default, help):
    """A config field with its --help text (the paper symbol and where the value comes from)."""
    return field(default=default, metadata={"help": help})


@dataclass
class Config:
    # task
    env: str = F("FetchPickAndPlace", "task: BitFlip, FetchReach, FetchPush, FetchSlide, FetchPickAndPlace, "
                 "FetchStack (2 blocks) or FetchStack1 ... FetchStack6")
    n_bits: int = F(10, "n, the number of bits of BitFlip (its horizon is n too)")
    discrete_bitflip: bool = F(True, "BitFlip's action is one of n+1 choices, learnt by DQN as in the HER paper; "
                               "--no-discrete-bitflip: a vector in [-1, 1]^(n+1) whose argmax chooses, learnt by DDPG")
    reward: str = F("sparse", "FetchStack's reward: sparse (0 when every block is placed, else -1) or step "
                    "(minus the number of blocks not placed)")
    seed: int = F(0, "one seed for python, numpy, torch, the envs and every sampler")
    # training loop, in the units of the HER paper
    epochs: int = F(50, "epochs; the test success rate is evaluated after each")
    cycles: int = F(50, "cycles per epoch (HER: 50)")
    num_envs: int = F(2, "episodes per cycle, envs stepped in lockstep (HER: rollout batch 2)")
    optim_steps: int = F(40, "optimisation steps per cycle (HER: 40)")
    test_episodes: int = F(10, "deterministic test episodes per evaluation (HER: 10)")
    # DDPG
    hidden: int = F(256, "units per hidden layer (HER: 256)")
    layers: int = F(3, "hidden layers of actor and critic (HER: 3)")
    lr_actor: float = F(1e-3, "Adam learning rate of the actor (HER: 1e-3)")
    lr_critic: float = F(1e-3, "Adam learning rate of the critic (HER: 1e-3)")
    gamma: float = F(0.98, "gamma, discount (HER: 0.98)")
    polyak: float = F(0.95, "tau, target networks <- tau*target + (1-tau)*main after each cycle (HER: 0.95)")
    batch_size: int | None = F(None, "N, minibatch rows (None: 256 without demos as in HER, 1024 with as in the paper)")
    buffer_size: int = F(1_000_000, "|R|, transitions kept in the agent's replay buffer (HER: 1e6)")
    action_l2: float = F(1.0, "weight of the L2 penalty on the actor's actions (HER: 1.0)")
    random_eps: float | None = F(None, "probability of a uniform random action (None: 0.3 HER, 0.1 with demos)")
    noise_eps: float | None = F(None, "std of Gaussian action noise, fraction of the range (None: 0.2 HER, 0.1 with demos)")
    clip_obs: float = F(200.0, "raw observations and goals are clipped to +-this (HER: 200)")
    norm_clip: float = F(5.0, "normalised inputs are clipped to +-this (HER: 5)")
    norm_eps: float = F(0.01, "lower bound of the normaliser's std (HER: 0.01)")
    # HER
    her: bool = F(True, "relabel goals with Hindsight Experience Replay")
    her_strategy: str = F("final", "final (the paper's: the episode's last achieved goal) or future")
    her_k: int = F(4, "k, relabelled goals per original one: a row is relabelled with prob k/(k+1) (HER: 4)")
    # demonstrations, Section IV
    demos: str = F("auto", "demo file (.npz) or minari:NAME (a local Minari dataset); 'auto' makes and caches scripted ones where a demonstrator "
                   "exists (FetchPickAndPlace, FetchPush, FetchStack); 'none' for none")
    n_demos: int = F(100, "demonstration episodes to use (paper: 100)")
    demo_rows: int = F(128, "N_D, rows of each minibatch taken from the demo buffer R_D (paper: 128)")
    lambda1: float | None = F(None, "lambda1, weight of the RL term grad J (None: 0.001 with demos, 1 without)")
    lambda2: float | None = F(None, "lambda2, weight of grad L_BC (None: 1/N_D, as in baselines)")
    bc: bool = F(True, "behaviour-cloning loss on the demo rows (Section IV-B)")
    qfilter: bool = F(True, "Q-filter: BC only where Q(s,a_demo) > Q(s,pi(s)) (Section IV-C)")
    bc_mean_kept: bool = F(False, "beyond the paper: L_BC is the mean over the demo rows the Q-filter keeps, "
                           "not the paper's sum with lambda2 = 1/N_D, so BC keeps its strength when the filter "
                           "drops most rows (as some other ports do)")
    qfilter_margin: float = F(0.0, "beyond the paper: keep a demo row's BC term unless Q(s,pi(s)) beats Q(s,a_demo) "
                              "by more than this many RMS Bellman errors of the critic on the batch's demo rows "
                              "(0: the paper's filter), so that the filter does not decide on the critic's noise")
    resets: bool = F(True, "start some training episodes from demonstration states (Section IV-D)")
    bc_only: bool = F(False, "behaviour cloning alone, the paper's BC baseline: the actor regresses on the demo "
                      "actions; no critic, no reward, no relabelling, no Q-filter, no resets")
    reset_prob: float = F(0.25, "probability of a demo-state reset per training episode (our choice: the paper "
                          "gives none; 3 in 4 episodes still start where the test episodes do)")
    # run
    run_dir: str = F("", "where logs and checkpoints go ('' : runs/<env>-<method>-s<seed>)")
    torch_threads: int = F(1, "torch threads per process (1: small MLPs gain little from more, and runs share the cores)")
    precision: str = F("fp32", "fp32, or bf16: the hidden layers' matmuls of the optimisation step in bfloat16 "
                       "(weights, Adam, normaliser, targets, losses and output layers stay fp32); auto: bf16 "
                       "where the CPU has native bf16 matmuls (AMX or AVX512-BF16), else fp32")
    device: str = F("cpu", "torch device of the networks, optimisers and minibatches: cpu, cuda, or auto "
                    "(cuda when available); acting always runs in numpy on the CPU")
    progress: bool = F(True, "show a progress bar")

    @property
    def uses_demos(self) -> bool:
        """'auto' means: demonstrations where a scripted demonstrator exists for the env."""
        if self.demos == "auto":
            return env_id(self.env) in demo_file.SCRIPTED_DEMO_ENVS
        return self.demos != "none"

    @property
    def bf16(self) -> bool:
        """Whether the optimisation step's hidden layers run in bfloat16 (resolving 'auto')."""
        return self.precision == "bf16" or (self.precision == "auto" and native_bf16_matmuls())

    @property
    def torch_device(self) -> torch.device:
        return torch.device("cuda" if self.device == "auto" and torch.cuda.is_available() else
                            "cpu" if self.device == "auto" else self.device)

    @property
    def strategy(self) -> str:
        """The HER strategy in effect: 'none' when HER is off (and for BC alone, which has no reward)."""
        return self.her_strategy if self.her and not self.bc_only else "none"

    def resolved(self) -> "Config":
        """Fill the None defaults, which differ between HER alone and the paper's method."""
        d = self.uses_demos
        return dataclasses.replace(
            self,
            qfilter=self.qfilter and not self.bc_only,      # BC alone has no critic to filter with
            resets=self.resets and not self.bc_only,
            batch_size=self.batch_size or (1024 if d else 256),
            random_eps=self.random_eps if self.random_eps is not None else (0.1 if d else 0.3),
            noise_eps=self.noise_eps if self.noise_eps is not None else (0.1 if d else 0.2),
            lambda1=self.lambda1 if self.lambda1 is not None else (0.001 if d else 1.0),
            lambda2=self.lambda2 if self.lambda2 is not None else 1.0 / self.demo_rows)

    def method_name(self) -> str:
        if self.bc_only:
            return "bc"
        if not self.uses_demos:
            dqn = env_id(self.env) == "BitFlip-v0" and self.discrete_bitflip     # DQNAgent learns it
            if self.her:
                return "her-dqn" if dqn else "her"
            return "dqn" if dqn else "ddpg"
        off = [n for n, on in (("bc", self.bc), ("qfilter", self.qfilter), ("resets", self.resets)) if not on]
        return "oe" + "".join(f"-no{n}" for n in off) + ("-bcmeankept" if self.bc_mean_kept else "") + \
            (f"-qmargin{self.qfilter_margin:g}" if self.qfilter_margin else "")


def native_bf16_matmuls() -> bool:
    """True where the CPU multiplies bfloat16 matrices natively (Intel AMX-BF16 or AVX512-BF16, which
    oneDNN uses): read from the CPU's flags, so elsewhere (most laptops) bf16 would only be emulated."""
    try:
        with open("/proc/cpuinfo") as f:
            flags = f.read()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


# ----------------------------------------------------------------------------------------------
# 2. Environments
# ----------------------------------------------------------------------------------------------

ENV_IDS = {"BitFlip": "BitFlip-v0", "FetchReach": "FetchReach-v4", "FetchPush": "FetchPush-v4",
           "FetchSlide": "FetchSlide-v4", "FetchPickAndPlace": "FetchPickAndPlace-v4",
           "FetchStack": "FetchStack2-v0", **{f"FetchStack{n}": f"FetchStack{n}-v0" for n in range(1, 7)}}


def env_id(name: str) -> str:
    if name in ENV_IDS:
        return ENV_IDS[name]
    if name in ENV_IDS.values():
        return name
    raise UsageError(f"unknown env {name!r}; choose one of {', '.join(ENV_IDS)}")


def make_env(cfg: Config, render_size: int | None = None) -> gym.Env:
    """The env of cfg; with render_size, rendering rgb_array frames of that width and height (videos)."""
    gid = env_id(cfg.env)
    if gid == "BitFlip-v0":
        if render_size:
            raise UsageError("BitFlip has no picture to render; --video needs a Fetch or FetchStack env")
        import bitflip  # noqa: F401  (registers BitFlip-v0)
        return gym.make(gid, n_bits=cfg.n_bits, discrete=cfg.discrete_bitflip, max_episode_steps=cfg.n_bits)
    render = {"render_mode": "rgb_array", "width": render_size, "height": render_size} if render_size else {}
    if gid.startswith("FetchStack"):
        import fetch_stack  # noqa: F401  (registers FetchStack1-v0 ... FetchStack6-v0)
        return gym.make(gid, reward_type=cfg.reward, **render)
    with contextlib.redirect_stderr(io.StringIO()):     # its import prints a notice about Adroit envs
        import gymnasium_robotics
    gym.register_envs(gymnasium_robotics)
    return consistent_observations(gym.make(gid, **render))


def consistent_observations(env: gym.Env) -> gym.Env:
    """Make a Fetch env's observation describe the state it is in.

    mj_step leaves positions and velocities of bodies one substep (2 ms) behind qpos and qvel. The
    Fetch tasks whose gripper is blocked (Reach, Push, Slide) call mj_forward after stepping and so
    observe the current state; FetchPickAndPlace does not, so its observation would lag its state
    and a reset to a recorded demo state (Section IV-D) could not reproduce the recorded
    observation. One mj_forward per step (about 1/20 of the physics) makes all four alike.
    """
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


def env_dims(env: gym.Env) -> dict:
    """Sizes of o, g and the stored action u, and the horizon T; a discrete action is stored as its
    index (u = 1) and the env's number of actions is n_actions (the DQN branch, DQNAgent)."""
    obs, act = env.observation_space, env.action_space
    dims = dict(o=obs["observation"].shape[0], g=obs["desired_goal"].shape[0], T=env.spec.max_episode_steps)
    if isinstance(act, gym.spaces.Discrete):
        return {**dims, "u": 1, "n_actions": int(act.n)}
    return {**dims, "u": act.shape[0]}


# ----------------------------------------------------------------------------------------------
# 3. Networks: pi(s, g) -> a in [-1, 1]^|A|, and Q(s, g, a)
# ----------------------------------------------------------------------------------------------


def mlp(n_in: int, n_out: int, hidden: int, layers: int) -> nn.Sequential:
    sizes = [n_in] + [hidden] * layers
    mods = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        mods += [nn.Linear(a, b), nn.ReLU(inplace=True)]
    return nn.Sequential(*mods, nn.Linear(sizes[-1], n_out))


def mlp_forward(net: nn.Sequential, x: torch.Tensor) -> torch.Tensor:
    """net(x), its output layer always in fp32: under bf16 autocast (--precision bf16) only the hidden
    layers run in bfloat16, whose 3 significant digits would blur returns near -50 or -N/(1-gamma)."""
    *hidden, out = net
    for layer in hidden:
        x = layer(x)
    with torch.autocast(x.device.type, enabled=False):
        return out(x.float())


class Actor(nn.Module):
    def __init__(self, n_in: int, n_act: int, hidden: int, layers: int):
        super().__init__()
        self.net = mlp(n_in, n_act, hidden, layers)

    def forward(self, x):                          # x: (B, o + g) normalised
        return torch.tanh(mlp_forward(self.net, x))     # (B, |A|), the env's actions are in [-1, 1]


class Critic(nn.Module):
    def __init__(self, n_in: int, n_act: int, hidden: int, layers: int):
        super().__init__()
        self.net = mlp(n_in + n_act, 1, hidden, layers)

    def forward(self, x, a):                    # (B, o + g), (B, |A|) -> (B,)
        return mlp_forward(self.net, torch.cat([x, a], dim=-1)).squeeze(-1)


# ----------------------------------------------------------------------------------------------
# 4. Normaliser
# ----------------------------------------------------------------------------------------------


class Normalizer:
    """Running mean and std of a vector input; x -> clip((x - mean) / std, -norm_clip, norm_clip).

    It keeps sums rather than means so that statistics from several workers add up exactly.
    """

    def __init__(self, size: int, eps: float, clip: float, device: torch.device = torch.device("cpu")):
        self.eps, self.clip, self.device = eps, clip, device
        self.sum = np.zeros(size, np.float64)
        self.sumsq = np.zeros(size, np.float64)
        self.count = 0
        self.mean = np.zeros(size, np.float32)
        self.std = np.ones(size, np.float32)
        self._refresh()

    def update(self, x: np.ndarray):
        """Add a batch to the statistics; with several workers, every worker's batch (summed)."""
        x = x.reshape(-1, self.sum.shape[0]).astype(np.float64)
        size = self.sum.shape[0]
        sums = allreduce_sum(np.concatenate([x.sum(0), np.square(x).sum(0), [x.shape[0]]]))
        self.sum += sums[:size]
        self.sumsq += sums[size:2 * size]
        self.count += int(sums[-1])
        self._refresh()

    def _refresh(self):
        if self.count:
            self.mean = (self.sum / self.count).astype(np.float32)
            var = self.sumsq / self.count - np.square(self.sum / self.count)
            self.std = np.sqrt(np.maximum(self.eps ** 2, var)).astype(np.float32)
        self._mean_t, self._std_t = torch.from_numpy(self.mean).to(self.device), torch.from_numpy(self.std).to(self.device)

    def __call__(self, x: torch.Tensor) -> torch.Tensor:
        return torch.clamp((x - self._mean_t) / self._std_t, -self.clip, self.clip)

    def numpy(self, x: np.ndarray) -> np.ndarray:
        """The same map on a numpy array (for acting, see Agent.act)."""
        return np.clip((x - self.mean) / self.std, -self.clip, self.clip)

    def state_dict(self) -> dict:
        return {"sum": torch.from_numpy(self.sum), "sumsq": torch.from_numpy(self.sumsq), "count": self.count}

    def load_state_dict(self, d: dict):
        self.sum, self.sumsq, self.count = d["sum"].numpy().copy(), d["sumsq"].numpy().copy(), int(d["count"])
        self._refresh()


# ----------------------------------------------------------------------------------------------
# 5. Replay buffer of whole episodes, and HER relabelling at sample time
# ----------------------------------------------------------------------------------------------


class EpisodeBuffer:
    """Whole episodes in arrays: o, ag of shape (E, T+1, .) and g, u of shape (E, T, .).

    Episodes are kept whole because HER needs, for each transition, the goals achieved later in its
    own episode. When full, the oldest episodes are overwritten (FIFO).
    """

    KEYS_T1 = ("o", "ag")   # one more entry than actions: the state after the last action
    KEYS_T = ("g", "u")

    def __init__(self, max_episodes: int, dims: dict):
        T = dims["T"]
        self.max_episodes, self.T = max_episodes, T
        self.data = {"o": np.zeros((max_episodes, T + 1, dims["o"]), np.float32),
                     "ag": np.zeros((max_episodes, T + 1, dims["g"]), np.float32),
                     "g": np.zeros((max_episodes, T, dims["g"]), np.float32),
                     "u": np.zeros((max_episodes, T, dims["u"]), np.float32)}
        self.next, self.size = 0, 0

    def store(self, episodes: dict):
        n = episodes["o"].shape[0]
        idx = (self.next + np.arange(n)) % self.max_episodes
        for k, arr in self.data.items():
            arr[idx] = episodes[k]
        self.next = int((self.next + n) % self.max_episodes)
        self.size = min(self.size + n, self.max_episodes)

    def sample(self, n: int, strategy: str, k: int, reward_fn, rng: np.random.Generator) -> dict:
        return sample_her_transitions(self.data, self.size, n, strategy, k, reward_fn, rng)

    def state_dict(self) -> dict:
        return {"next": self.next, "size": self.size,
                **{k: torch.from_numpy(v[:self.size]) for k, v in self.data.items()}}

    def load_state_dict(self, d: dict):
        self.next, self.size = int(d["next"]), int(d["size"])
        for k, arr in self.data.items():
            arr[:self.size] = d[k].numpy()


def her_goal_index(t: np.ndarray, T: int, strategy: str, rng: np.random.Generator) -> np.ndarray:
    """Index into ag (0..T) of the achieved goal that replaces the goal of the transition at time t.

    final:  T, the episode's last achieved goal (the strategy of Nair et al.).
    future: a uniform t' in [t+1, T], an achieved goal later in the same episode (HER paper, k per t).
    """
    if strategy == "final":
        return np.full_like(t, T)
    if strategy == "future":
        return t + 1 + np.floor(rng.random(t.shape) * (T - t)).astype(t.dtype)
    raise ValueError(f"unknown HER strategy {strategy!r}")


def sample_her_transitions(data: dict, n_episodes: int, n: int, strategy: str, k: int, reward_fn,
                           rng: np.random.Generator) -> dict:
    """n transitions (o, g, u, o2, r) uniformly from the first n_episodes episodes of `data`.

    With strategy final or future, each row's goal is replaced with probability k/(k+1) by an
    achieved goal of its own episode (HER, Section 3.3), and the reward is recomputed for the new
    goal by the env's own compute_reward: r = r(ag', g), ag' being the goal achieved after the step.
    strategy 'none' keeps every goal (plain DDPG).
    """
    T = data["u"].shape[1]
    ep = rng.integers(0, n_episodes, n)
    t = rng.integers(0, T, n)
    g = data["g"][ep, t]                                      # (n, |g|), a copy
    if strategy != "none":
        relabel = rng.random(n) < k / (k + 1.0)
        t_goal = her_goal_index(t[relabel], T, strategy, rng)
        g[relabel] = data["ag"][ep[relabel], t_goal]
    batch = {"o": data["o"][ep, t], "g": g, "u": data["u"][ep, t], "o2": data["o"][ep, t + 1]}
    if reward_fn is not None:                                 # BC alone reads no reward
        batch["r"] = np.asarray(reward_fn(data["ag"][ep, t + 1], g), np.float32)
    return batch


def goal_reward_fn(env: gym.Env):
    """The env's own vectorised r(achieved_goal, desired_goal), used for every relabelled goal."""
    compute = env.unwrapped.compute_reward
    return lambda ag, g: compute(ag, g, None)


# ----------------------------------------------------------------------------------------------
# 6. Demonstrations (Section IV-A): the demo buffer R_D and the mixed minibatch
# ----------------------------------------------------------------------------------------------


def demos_for_run(cfg: Config, dims: dict, rank: int = 0, world: int = 1, state_shapes: dict | None = None):
    """This worker's share of the run's first n_demos demonstrations (demo_file.Demos): from cfg.demos, or
    for 'auto' the cached scripted ones (`python oe.py` makes them on first use: demos.ensure_cached).
    state_shapes (sim_state_shapes of the env) makes a file's simulator states fit the env."""
    gid = env_id(cfg.env)
    path = demo_file.cache_path(gid, cfg.n_demos) if cfg.demos == "auto" else cfg.demos
    if cfg.demos == "auto" and not os.path.isfile(path):
        raise UsageError(f"no cached scripted demos at {path}; `python oe.py` makes them on first use, as does "
                         f"demos.ensure_cached(cfg)")
    try:
        demos = demo_file.load(path, gid, dims, episodes=cfg.n_demos, state_shapes=state_shapes)
        if cfg.resets:
            demos.state_at(0, 0)            # refuses files without simulator states, in one line
        return demos.subset(slice(0, cfg.n_demos)).shard(rank, world)
    except demo_file.DemoFileError as e:
        raise UsageError(str(e)) from None


def demo_buffer(demos, dims: dict) -> EpisodeBuffer:
    """R_D: the demonstrations, in the same format as the agent's buffer R and never overwritten."""
    buf = EpisodeBuffer(len(demos.u), dims)
    buf.store({"o": demos.o, "ag": demos.ag, "g": demos.g, "u": demos.u})
    return buf


def sample_minibatch(cfg: Config, buffer: EpisodeBuffer, demo_buf: EpisodeBuffer | None, reward_fn,
                     rng: np.random.Generator) -> dict:
    """N rows: N - N_D from R and N_D from R_D when demos are used, else N from R.

    `is_demo` marks the demo rows, the only rows the BC loss and the Q-filter look at.
    """
    n_demo = cfg.demo_rows if demo_buf is not None else 0
    parts = [buffer.sample(cfg.batch_size - n_demo, cfg.strategy, cfg.her_k, reward_fn, rng)]
    if n_demo:
        parts.append(demo_buf.sample(n_demo, cfg.strategy, cfg.her_k, reward_fn, rng))
    batch = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    batch["is_demo"] = np.arange(cfg.batch_size) >= cfg.batch_size - n_demo
    return batch


# ----------------------------------------------------------------------------------------------
# 7. Losses
# ----------------------------------------------------------------------------------------------


def critic_target(r: torch.Tensor, q_next: torch.Tensor, gamma: float, clip_return: float) -> torch.Tensor:
    """y = r + gamma * Q'(s', pi'(s')), clipped to [-clip_return, 0] (HER code), clip_return = -r_min/(1-gamma)."""
    return torch.clamp(r + gamma * q_next, -clip_return, 0.0)


def dqn_target(r: torch.Tensor, q_next: torch.Tensor, gamma: float, clip_return: float) -> torch.Tensor:
    """y = r + gamma * max_a' Q'(s', a'), clipped like critic_target: the DQN branch (discrete actions),
    q_next (B, |A|) holding the target network's Q-value of every action at s'."""
    return critic_target(r, q_next.max(-1).values, gamma, clip_return)


def critic_loss(q: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """L_Q = mean_i (Q(s_i, a_i) - y_i)^2, the DDPG critic's Bellman error."""
    return torch.mean(torch.square(q - y))


def q_filter_mask(q_demo: torch.Tensor, q_pi: torch.Tensor, margin=0.0) -> torch.Tensor:
    """1[Q(s_i, a_i) > Q(s_i, pi(s_i))], row by row (Section IV-C): the demonstrator's action is
    cloned only where the critic judges it better than the actor's own. Beyond the paper
    (--qfilter-margin k): 1[Q(s_i, a_i) + k sigma_D > Q(s_i, pi(s_i))], sigma_D the critic's RMS Bellman
    error on the demo rows, so that a demo action is dropped only where the critic is surer than its error."""
    return q_demo + margin > q_pi


def bc_loss(pi: torch.Tensor, a: torch.Tensor, keep: torch.Tensor) -> torch.Tensor:
    """L_BC = sum_i ||pi(s_i) - a_i||^2 over the rows where keep is true (Section IV-B).

    keep = is_demo & Q-filter mask, so the loss is zero on every agent row.
    """
    return torch.sum(torch.square(pi - a).sum(-1) * keep)


def actor_loss(q_pi: torch.Tensor, pi: torch.Tensor, l_bc: torch.Tensor, cfg: Config) -> torch.Tensor:
    """The actor follows lambda1 * grad J - lambda2 * grad L_BC (Section IV-B), i.e. it minimises

        lambda1 * (-mean Q(s, pi(s)) + action_l2 * mean pi^2)  +  lambda2 * L_BC.

    One expression for every variant: without demos l_bc is 0, and --no-bc drops only its term.
    """
    l_rl = -q_pi.mean() + cfg.action_l2 * torch.square(pi).mean()
    return cfg.lambda1 * l_rl + (cfg.lambda2 * l_bc if cfg.bc else 0.0)


# ----------------------------------------------------------------------------------------------
# 8. The agent: acting, the update step, the target networks
# ----------------------------------------------------------------------------------------------


class Agent:
    def __init__(self, cfg: Config, dims: dict, r_min: float):
        self.cfg = cfg
        self.device = device = cfg.torch_device
        # every true return lies in [r_min/(1-gamma), 0], so the critic's targets are clipped to it
        self.clip_return = -r_min / (1.0 - cfg.gamma)
        n_in = dims["o"] + dims["g"]
        self.o_norm = Normalizer(dims["o"], cfg.norm_eps, cfg.norm_clip, device)
        self.g_norm = Normalizer(dims["g"], cfg.norm_eps, cfg.norm_clip, device)
        self.actor = Actor(n_in, dims["u"], cfg.hidden, cfg.layers).to(device)
        self.critic = Critic(n_in, dims["u"], cfg.hidden, cfg.layers).to(device)
        self.actor_targ, self.critic_targ = copy.deepcopy(self.actor), copy.deepcopy(self.critic)
        for p in [*self.actor_targ.parameters(), *self.critic_targ.parameters()]:
            p.requires_grad_(False)
        # fused Adam: one kernel for all of a net's parameters instead of several ops per tensor
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr_actor, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr_critic, fused=True)
        self.refresh_acting_weights()

    def refresh_acting_weights(self):
        """The actor's (W^T, b) per layer in numpy, for Agent.act. On the CPU they are views sharing the
        parameters' memory (the optimiser and load_state_dict update in place, so they are always
        current); on another device, a copy, refreshed after every optimisation phase."""
        self._acting_layers = [(m.weight.detach().cpu().numpy().T, m.bias.detach().cpu().numpy())
                               for m in self.acting_net() if isinstance(m, nn.Linear)]

    def acting_net(self) -> nn.Sequential:
        return self.actor.net

    def autocast(self):
        """The optimisation step's precision: bf16 autocast of the hidden layers' matmuls, or nothing."""
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.cfg.bf16)

    def tensor(self, x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(x, device=self.device)

    def inputs(self, o: np.ndarray, g: np.ndarray) -> torch.Tensor:
        """(B, |o| + |g|): raw o and g clipped to +-clip_obs, then normalised."""
        c = self.cfg.clip_obs
        o = torch.as_tensor(np.clip(o, -c, c), dtype=torch.float32, device=self.device)
        g = torch.as_tensor(np.clip(g, -c, c), dtype=torch.float32, device=self.device)
        return torch.cat([self.o_norm(o), self.g_norm(g)], dim=-1)

    def update_normalizer(self, transitions: dict):
        c = self.cfg.clip_obs
        self.o_norm.update(np.clip(transitions["o"], -c, c))
        self.g_norm.update(np.clip(transitions["g"], -c, c))

    def acting_forward(self, o: np.ndarray, g: np.ndarray) -> np.ndarray:
        """The acting network's output (before the actor's tanh) for a batch of envs, in numpy on
        views of its own parameters: at a batch of a few envs, torch's per-operation dispatch costs
        more than the arithmetic (about 3x; the benchmark's row (c)), and acting happens at every
        env step. Same function, same weights."""
        c = self.cfg.clip_obs
        x = np.concatenate([self.o_norm.numpy(np.clip(o, -c, c)), self.g_norm.numpy(np.clip(g, -c, c))], axis=-1)
        for w_t, b in self._acting_layers[:-1]:
            x = np.maximum(x @ w_t + b, 0.0)
        w_t, b = self._acting_layers[-1]
        return x @ w_t + b

    def act(self, o: np.ndarray, g: np.ndarray, explore: bool, rng: np.random.Generator) -> np.ndarray:
        """pi(s, g) for a batch of envs; with exploration (HER code): Gaussian noise of std
        noise_eps, then with probability random_eps a uniform random action instead."""
        u = np.tanh(self.acting_forward(o, g))
        if explore:
            u = np.clip(u + self.cfg.noise_eps * rng.standard_normal(u.shape), -1.0, 1.0)
            random = rng.random(u.shape[0]) < self.cfg.random_eps
            u[random] = rng.uniform(-1.0, 1.0, (int(random.sum()), u.shape[1]))
        return u.astype(np.float32)

    def update(self, batch: dict, defer_actor_step: bool = False) -> dict:
        """One DDPG step on a minibatch: the critic on L_Q, then the actor on lambda1 J - lambda2 L_BC.

        Under --precision bf16 the forward and backward passes run in autocast: the hidden layers'
        matmuls in bfloat16, everything else (output layers, y, the losses, Adam) in fp32.

        defer_actor_step (workers): the actor's gradient is averaged and applied at the start of the next
        update, in the same all-reduce as that update's critic gradient, so that workers meet once per
        update, not twice. The numbers are those of the plain order: the critic's loss depends on the
        actor only through the target actor, so the next critic gradient is the same before or after
        this actor step. finish_updates() applies the last one."""
        cfg = self.cfg
        x, x2 = self.inputs(batch["o"], batch["g"]), self.inputs(batch["o2"], batch["g"])
        a, r = self.tensor(batch["u"]), self.tensor(batch["r"])
        # demo rows are the last N_D rows of the batch (sample_minibatch puts them there)
        n = len(batch["is_demo"])
        n_demo = int(batch["is_demo"].sum())
        d = slice(n - n_demo, None)

        y = self.bellman_target(x2, r)
        with self.autocast():
            q_sa = self.critic(x, a)
            l_q = critic_loss(q_sa, y)
        self.critic_opt.zero_grad(set_to_none=True)
        l_q.backward()
        allreduce_grads(self.critic, *([self.actor] if self.actor_step_pending else []))
        if self.actor_step_pending:
            self.actor_opt.step()
            self.actor_step_pending = False
        self.critic_opt.step()

        self.critic.requires_grad_(False)       # the actor's loss moves the actor only
        with self.autocast():
            pi = self.actor(x)
            # Q(s, pi(s)) on every row and Q(s_i, a_i), the demonstrator's action, in one pass of the
            # critic; no gradient reaches the critic or the demo actions, only pi
            q_both = self.critic(torch.cat([x, x[d]]), torch.cat([pi, a[d]]))
        q_pi, q_demo = q_both[:n], q_both[n:].detach()
        # --qfilter-margin: in units of sigma_D, the RMS Bellman error of the (pre-step) critic on the demo rows
        margin = cfg.qfilter_margin * critic_loss(q_sa[d].detach(), y[d]).sqrt() if cfg.qfilter_margin else 0.0
        mask_q = q_filter_mask(q_demo, q_pi[d].detach(), margin) if cfg.qfilter else \
            torch.ones_like(q_demo, dtype=torch.bool)
        keep = torch.cat([torch.zeros(n - n_demo, dtype=torch.bool, device=self.device), mask_q])
        l_bc = bc_loss(pi, a, keep)
        # --bc-mean-kept: lambda2 * n_demo / kept = 1 / kept, the mean over the kept rows
        l_pi = actor_loss(q_pi, pi, l_bc * n_demo / keep.sum().clamp(min=1) if cfg.bc_mean_kept else l_bc, cfg)
        self.actor_opt.zero_grad(set_to_none=True)
        l_pi.backward()
        self.critic.requires_grad_(True)
        self.actor_step_pending = True
        if not defer_actor_step:
            self.finish_updates()

        stats = {"critic_loss": l_q.item(), "actor_loss": l_pi.item(), "q_pi": q_pi.mean().item()}
        if n_demo:
            stats.update(bc_loss=l_bc.item() / n_demo, qfilter_accept=mask_q.float().mean().item(),
                         q_demo=q_demo.mean().item(), q_pi_demo=q_pi[d].mean().item())
        return stats

    actor_step_pending = False      # an actor gradient that update(..., defer_actor_step=True) has not applied

    def finish_updates(self):
        """Average and apply an actor gradient that update(..., defer_actor_step=True) left pending."""
        if self.actor_step_pending:
            allreduce_grads(self.actor)
            self.actor_opt.step()
            self.actor_step_pending = False

    @torch.no_grad()
    def bellman_target(self, x2: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
        """The critic's regression target y = r + gamma * Q'(s', pi'(s')), from the target networks
        (their hidden layers in bf16 under --precision bf16; Q' and y in fp32)."""
        with self.autocast():
            q_next = self.critic_targ(x2, self.actor_targ(x2))
        return critic_target(r, q_next, self.cfg.gamma, self.clip_return)

    def update_bc(self, batch: dict) -> dict:
        """Behaviour cloning alone, the paper's BC baseline: the actor minimises lambda2 * L_BC over
        demo rows only (every row kept); no critic, no reward."""
        x, a = self.inputs(batch["o"], batch["g"]), self.tensor(batch["u"])
        with self.autocast():
            pi = self.actor(x)
        l_bc = bc_loss(pi, a, torch.ones(len(a), dtype=torch.bool, device=self.device))
        loss = self.cfg.lambda2 * l_bc
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        allreduce_grads(self.actor)
        self.actor_opt.step()
        return {"actor_loss": loss.item(), "bc_loss": l_bc.item() / len(a)}

    @torch.no_grad()
    def update_targets(self):
        """theta' <- polyak * theta' + (1 - polyak) * theta, once per cycle (HER code)."""
        for name in self.NETWORKS[:len(self.NETWORKS) // 2]:
            net, targ = getattr(self, name), getattr(self, name + "_targ")
            for p, p_targ in zip(net.parameters(), targ.parameters()):
                p_targ.mul_(self.cfg.polyak).add_(p, alpha=1.0 - self.cfg.polyak)

    NETWORKS = ("actor", "critic", "actor_targ", "critic_targ")
    OPTIMISERS = ("actor_opt", "critic_opt")

    def state_dict(self) -> dict:
        return {name: getattr(self, name).state_dict() for name in self.NETWORKS + self.OPTIMISERS + ("o_norm", "g_norm")}

    def load_state_dict(self, d: dict):
        for name, sd in d.items():
            getattr(self, name).load_state_dict(sd)
        self.refresh_acting_weights()


class DQNAgent(Agent):
    """DQN with HER for a discrete action space, as the HER paper learnt bit-flipping: Q(s, g) has
    one output per action, acting is greedy with probability random_eps of a uniform random action,
    and the target is y = r + gamma * max_a' Q'(s', a'), clipped like DDPG's. Same normaliser, episode
    buffer, relabelling, target networks and training loop; no actor, so no demonstrations."""

    NETWORKS = ("q", "q_targ")
    OPTIMISERS = ("q_opt",)

    def __init__(self, cfg: Config, dims: dict, r_min: float):
        self.cfg = cfg
        self.device = device = cfg.torch_device
        self.clip_return = -r_min / (1.0 - cfg.gamma)
        self.o_norm = Normalizer(dims["o"], cfg.norm_eps, cfg.norm_clip, device)
        self.g_norm = Normalizer(dims["g"], cfg.norm_eps, cfg.norm_clip, device)
        self.q = mlp(dims["o"] + dims["g"], dims["n_actions"], cfg.hidden, cfg.layers).to(device)
        self.q_targ = copy.deepcopy(self.q).requires_grad_(False)
        self.q_opt = torch.optim.Adam(self.q.parameters(), lr=cfg.lr_critic, fused=True)
        self.refresh_acting_weights()

    def acting_net(self) -> nn.Sequential:
        return self.q

    def act(self, o: np.ndarray, g: np.ndarray, explore: bool, rng: np.random.Generator) -> np.ndarray:
        """argmax_a Q(s, g, a) per env, stored as the action's index; exploring, with probability
        random_eps a uniform random action instead (epsilon-greedy)."""
        q = self.acting_forward(o, g)
        a = q.argmax(-1)
        if explore:
            random = rng.random(len(a)) < self.cfg.random_eps
            a[random] = rng.integers(0, q.shape[1], int(random.sum()))
        return a[:, None].astype(np.float32)

    def update(self, batch: dict, defer_actor_step: bool = False) -> dict:
        """One DQN step: L_Q = mean (Q(s, g, a) - y)^2, y = r + gamma * max_a' Q'(s', g, a')."""
        x, x2 = self.inputs(batch["o"], batch["g"]), self.inputs(batch["o2"], batch["g"])
        a, r = self.tensor(batch["u"][:, 0]).long(), self.tensor(batch["r"])
        with torch.no_grad(), self.autocast():
            q_next = mlp_forward(self.q_targ, x2)
        y = dqn_target(r, q_next, self.cfg.gamma, self.clip_return)
        with self.autocast():
            q = mlp_forward(self.q, x).gather(1, a[:, None]).squeeze(1)
        l_q = critic_loss(q, y)
        self.q_opt.zero_grad(set_to_none=True)
        l_q.backward()
        allreduce_grads(self.q)
        self.q_opt.step()
        return {"critic_loss": l_q.item(), "q_pi": q.mean().item()}


def make_agent(cfg: Config, dims: dict, r_min: float) -> Agent:
    """DDPG for continuous actions, DQN for discrete ones: chosen by the env's action space."""
    return (DQNAgent if "n_actions" in dims else Agent)(cfg, dims, r_min)


# ----------------------------------------------------------------------------------------------
# 9. Rollouts, resets to demonstration states (Section IV-D), evaluation
# ----------------------------------------------------------------------------------------------


def get_sim_state(env: gym.Env) -> dict:
    """The simulator state a demonstration records at every step: joints and mocap pose."""
    d = env.unwrapped.data
    return {k: getattr(d, k).copy() for k in demo_file.STATE_KEYS}


def sim_state_shapes(env: gym.Env) -> dict | None:
    """The shape of each part of get_sim_state's state in this env (None for an env without a simulator)."""
    return {k: v.shape for k, v in get_sim_state(env).items()} if hasattr(env.unwrapped, "data") else None


def set_sim_state(env: gym.Env, state: dict, goal: np.ndarray) -> dict:
    """Put the simulator in `state` with `goal` as the goal, and return the observation there."""
    import mujoco
    u = env.unwrapped
    for k in demo_file.STATE_KEYS:
        getattr(u.data, k)[:] = state[k]
    u.goal = np.array(goal, dtype=np.float64)
    mujoco.mj_forward(u.model, u.data)
    return u._get_obs()


def reset_to_demo_state(env: gym.Env, demos, rng: np.random.Generator) -> dict:
    """Section IV-D: sample a demonstration D = (s_0, a_0, ..., s_T), a state s_i of it, restart the
    simulator in s_i, and make D's final achieved goal the episode's goal. Returns the observation."""
    d = int(rng.integers(len(demos.u)))
    i = int(rng.integers(demos.u.shape[1]))
    return set_sim_state(env, demos.state_at(d, i), goal=demos.ag[d, -1])


def rollout(envs: list, agent: Agent, dims: dict, rng: np.random.Generator, explore: bool,
            demos=None, reset_prob: float = 0.0) -> tuple[dict, dict]:
    """One episode in each env, stepped in lockstep with one batched actor call per step.

    Returns the episodes in the buffer's layout and their statistics (final success, demo resets).
    """
    K, T = len(envs), dims["T"]
    ep = {"o": np.empty((K, T + 1, dims["o"]), np.float32), "ag": np.empty((K, T + 1, dims["g"]), np.float32),
          "g": np.empty((K, T, dims["g"]), np.float32), "u": np.empty((K, T, dims["u"]), np.float32)}
    g = np.empty((K, dims["g"]), np.float32)
    from_demo = np.zeros(K, bool)
    for i, env in enumerate(envs):
        obs, _ = env.reset()
        if demos is not None and rng.random() < reset_prob:
            obs, from_demo[i] = reset_to_demo_state(env, demos, rng), True
        ep["o"][i, 0], ep["ag"][i, 0], g[i] = obs["observation"], obs["achieved_goal"], obs["desired_goal"]
    success = np.zeros(K, np.float32)
    first_success = np.full(K, np.nan)      # the step at which each episode first met its goal
    for t in range(T):
        u = agent.act(ep["o"][:, t], g, explore, rng)
        ep["g"][:, t], ep["u"][:, t] = g, u
        for i, env in enumerate(envs):
            obs, _, _, _, info = env.step(u[i])
            ep["o"][i, t + 1], ep["ag"][i, t + 1] = obs["observation"], obs["achieved_goal"]
            success[i] = info["is_success"]
            if success[i] and np.isnan(first_success[i]):
                first_success[i] = t + 1
    return ep, {"success": success, "from_demo": from_demo, "first_success": first_success}


def play_test_episodes(envs: list, agent: Agent, dims: dict, n_episodes: int, rng: np.random.Generator) -> dict:
    """n test episodes of the deterministic policy (no noise, no resets): per episode, success at the
    last step, the step at which the goal was first met (nan if never), and the achieved and desired
    goals at the last step (to tell which blocks of a tower were in place)."""
    success, first, achieved, desired = [], [], [], []
    while len(success) < n_episodes:
        ep, stats = rollout(envs, agent, dims, rng, explore=False)
        success.extend(stats["success"])
        first.extend(stats["first_success"])
        achieved.extend(ep["ag"][:, -1])
        desired.extend(ep["g"][:, -1])
    return {"success": np.asarray(success[:n_episodes], np.float64), "first_success": np.asarray(first[:n_episodes]),
            "final_achieved_goal": np.asarray(achieved[:n_episodes]), "goal": np.asarray(desired[:n_episodes])}


def summarise_episodes(success: np.ndarray, first_success: np.ndarray) -> dict:
    """Success rate over all episodes; median first-success step over the successful ones."""
    steps = first_success[np.asarray(success, bool)]
    return {"episodes": len(success), "success": float(np.mean(success)),
            "median_steps_to_success": float(np.median(steps)) if len(steps) else math.nan}


def evaluate(envs: list, agent: Agent, dims: dict, n_episodes: int, rng: np.random.Generator) -> float:
    """Test success rate, averaged over every worker's episodes."""
    local = play_test_episodes(envs, agent, dims, n_episodes, rng)["success"]
    total, count = allreduce_sum(np.array([local.sum(), len(local)]))
    return float(total / count)


# ----------------------------------------------------------------------------------------------
# 10. Training loop, logging, checkpoints
# ----------------------------------------------------------------------------------------------

RANK_SEED_STRIDE = 1_000_003     # worker r draws from seed + r * stride: distinct streams from one seed
ENV_SEEDS_PER_RUN = 10_000       # env seeds of run seed s start at s * this (train envs, then test envs)


class Run:
    """Everything a training run holds; what `state_dict` returns is exactly what a resume needs."""

    def __init__(self, cfg: Config):
        self.cfg = cfg = cfg.resolved()
        self.rank, self.world = world()
        torch.set_num_threads(cfg.torch_threads)
        torch.manual_seed(cfg.seed)                 # the same initial networks on every worker
        self.rng = np.random.default_rng(cfg.seed + RANK_SEED_STRIDE * self.rank)
        self.envs = [make_env(cfg) for _ in range(cfg.num_envs)]
        self.eval_envs = [make_env(cfg) for _ in range(cfg.num_envs)]
        first_env_seed = cfg.seed * ENV_SEEDS_PER_RUN + self.rank * 2 * cfg.num_envs
        for i, env in enumerate(self.envs + self.eval_envs):
            env.reset(seed=first_env_seed + i)      # seeds each env's own generator once
        self.dims = env_dims(self.envs[0])
        self.reward_fn = goal_reward_fn(self.envs[0])
        self.agent = make_agent(cfg, self.dims, min_reward(self.envs[0]))
        broadcast_parameters(*(getattr(self.agent, name) for name in self.agent.NETWORKS))
        self.buffer = EpisodeBuffer(max(1, cfg.buffer_size // self.dims["T"]), self.dims)
        self.demos, self.demo_buf = None, None
        if cfg.uses_demos:
            self.demos = demos_for_run(cfg, self.dims, self.rank, self.world, sim_state_shapes(self.envs[0]))
            self.demo_buf = demo_buffer(self.demos, self.dims)
            self.agent.update_normalizer(self.demo_buf.sample(
                self.demo_buf.size * self.dims["T"], cfg.strategy, cfg.her_k, self.reward_fn, self.rng))
        self.epoch, self.env_steps, self.optim_steps, self.history = 0, 0, 0, []

    def train_epoch(self) -> dict:
        cfg, dims = self.cfg, self.dims
        t0, steps0 = time.time(), self.env_steps
        stats, successes, from_demo = [], [], []
        bar = _progress(range(cfg.cycles), f"epoch {self.epoch + 1}/{cfg.epochs}", cfg.progress)
        for _ in bar:
            reset_prob = cfg.reset_prob if cfg.resets else 0.0
            ep, ep_stats = rollout(self.envs, self.agent, dims, self.rng, explore=True,
                                   demos=self.demos, reset_prob=reset_prob)
            self.env_steps += len(self.envs) * dims["T"] * self.world      # every worker's steps
            successes.extend(ep_stats["success"])
            from_demo.extend(ep_stats["from_demo"])
            if cfg.bc_only:       # BC alone learns from the demos only: its own episodes are not kept
                for _ in range(cfg.optim_steps):
                    stats.append(self.agent.update_bc(self.demo_buf.sample(cfg.demo_rows, "none", 0, None, self.rng)))
                    self.optim_steps += 1
                self.agent.refresh_acting_weights()
                continue
            self.buffer.store(ep)
            # the normaliser sees the new episodes' transitions, relabelled as training will see them
            self.agent.update_normalizer(sample_her_transitions(
                ep, len(self.envs), len(self.envs) * dims["T"], cfg.strategy, cfg.her_k, self.reward_fn, self.rng))
            for _ in range(cfg.optim_steps):
                batch = sample_minibatch(cfg, self.buffer, self.demo_buf, self.reward_fn, self.rng)
                stats.append(self.agent.update(batch, defer_actor_step=self.world > 1))
                self.optim_steps += 1
            self.agent.finish_updates()
            self.agent.update_targets()
            self.agent.refresh_acting_weights()
        test_success = evaluate(self.eval_envs, self.agent, dims, cfg.test_episodes, self.rng)
        self.epoch += 1
        row = {"epoch": self.epoch, "env_steps": self.env_steps, "optim_steps": self.optim_steps,
               "test_success": test_success, "train_success": float(np.mean(np.asarray(successes, np.float64))),
               "demo_reset_frac": float(np.mean(from_demo))}
        self.logged = [key for key in ("critic_loss", "actor_loss", "q_pi") + DEMO_FIELDS if key in stats[0]]
        for key in ("critic_loss", "actor_loss", "q_pi") + DEMO_FIELDS:
            row[key] = float(np.mean([s[key] for s in stats])) if key in stats[0] else math.nan
        wall = time.time() - t0
        row["wall_s"] = (self.history[-1]["wall_s"] if self.history else 0.0) + wall
        row["env_steps_per_s"] = (self.env_steps - steps0) / wall
        self.history.append(row)
        return row

    def worker_state(self) -> dict:
        """What is this worker's own: its replay buffer and its random generators."""
        return {"buffer": self.buffer.state_dict(), "rng": self.rng.bit_generator.state,
                "torch_rng": torch.get_rng_state(),
                "env_rngs": [e.unwrapped.np_random.bit_generator.state for e in self.envs + self.eval_envs]}

    def state_dict(self) -> dict:
        """The shared state once, and every worker's own state (gathered to rank 0: with several
        workers every rank must call this together), so that a resume is exact for any worker count."""
        workers = gather_to_first(self.worker_state())
        return {"format": CHECKPOINT_FORMAT, "config": dataclasses.asdict(self.cfg), "env_id": env_id(self.cfg.env),
                "dims": self.dims,
                "epoch": self.epoch, "env_steps": self.env_steps, "optim_steps": self.optim_steps,
                "history": self.history, "agent": self.agent.state_dict(), "workers": workers}

    def load_state_dict(self, d: dict):
        """Everything, exactly: the shared state, and this rank's own buffer and generators."""
        if d["dims"] != self.dims:
            raise UsageError(f"checkpoint dimensions {d['dims']} do not match env {self.cfg.env}: {self.dims}")
        # checkpoints of single-process runs before per-worker state kept it at the top level
        workers = d.get("workers") or [{k: d[k] for k in ("buffer", "rng", "torch_rng", "env_rngs")}]
        if len(workers) != self.world:
            raise UsageError(f"the checkpoint was written by {len(workers)} worker(s); resume it with the same "
                             f"number (now {self.world}), e.g. torchrun --nproc_per_node={len(workers)}")
        self.epoch, self.env_steps, self.optim_steps = d["epoch"], d["env_steps"], d["optim_steps"]
        self.history = d["history"]
        self.agent.load_state_dict(d["agent"])
        own = workers[self.rank]
        self.buffer.load_state_dict(own["buffer"])
        self.rng.bit_generator.state = own["rng"]
        torch.set_rng_state(own["torch_rng"])
        for env, state in zip(self.envs + self.eval_envs, own["env_rngs"]):
            env.unwrapped.np_random.bit_generator.state = state


def write_logs(run: Run):
    """progress.csv (every logged figure, one row per epoch) and success.png (test success vs env steps),
    each written atomically (write_atomically): a failure stops the run in one line naming the file."""
    d, epoch = run.cfg.run_dir, run.epoch

    def csv_rows(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=LOG_FIELDS)
            w.writeheader()
            w.writerows(run.history)
    write_atomically(os.path.join(d, "progress.csv"), csv_rows, "log", epoch)
    import plot_results
    curve = {k: np.array([row[k] for row in run.history]) for k in ("env_steps", "test_success")}
    write_atomically(os.path.join(d, "success.png"), lambda tmp: plot_results.plot(
        {run.cfg.method_name(): {run.cfg.seed: curve}}, tmp, f"{run.cfg.env} seed {run.cfg.seed}"), "plot", epoch)


def start_run_dir(run: Run):
    """The run directory and its config.json (atomically), or one line saying why they cannot be written."""
    try:
        os.makedirs(run.cfg.run_dir, exist_ok=True)
    except OSError as e:
        raise UsageError(f"cannot create the run directory {run.cfg.run_dir}: {e.strerror or e}") from None

    def config(tmp):
        with open(tmp, "w") as f:
            json.dump({**dataclasses.asdict(run.cfg), "workers": run.world}, f, indent=2)
    write_atomically(os.path.join(run.cfg.run_dir, "config.json"), config, "config")


def train(cfg: Config, resume: dict | None = None) -> Run:
    """Train for cfg.epochs epochs, logging and checkpointing after each; resume from a checkpoint dict."""
    run = Run(cfg)
    cfg = run.cfg
    writer = run.rank == 0                          # only rank 0 logs and checkpoints
    if resume is not None:
        try:
            run.load_state_dict(resume)
        except (KeyError, IndexError, TypeError, ValueError, RuntimeError, AttributeError) as e:
            raise UsageError(f"the checkpoint does not fit this run ({type(e).__name__}: {e})".splitlines()[0]) from None
    elif writer:
        start_run_dir(run)
    tensorboard = tensorboard_writer(run) if writer else None
    while run.epoch < cfg.epochs:
        row = run.train_epoch()
        check_finite(run, row)
        state = run.state_dict()                    # every worker takes part: it gathers their buffers
        if writer:
            print(epoch_summary(row), flush=True)
            # the checkpoint first: the logs are made from its history, so a resume rewrites them if
            # they fail; the other order could leave progress.csv an epoch ahead of the checkpoint
            save_checkpoint(state, os.path.join(cfg.run_dir, CHECKPOINT))
            write_logs(run)
            log_tensorboard(tensorboard, row)
    if tensorboard is not None:
        tensorboard.close()
    barrier()                                       # no worker returns before rank 0's last checkpoint
    return run


if __name__ == "__main__":
    import cli   # the command line (cli.py); it imports this file as the module `oe`, as demos.py does
    sys.exit(cli.cli())
