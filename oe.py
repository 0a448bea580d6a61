"""Overcoming Exploration in Reinforcement Learning with Demonstrations, in one file.

Nair, McGrew, Andrychowicz, Zaremba, Abbeel, ICRA 2018 (arXiv 1709.10089), built on DDPG (Lillicrap et al.
2016) and Hindsight Experience Replay (Andrychowicz et al. 2017, arXiv 1707.01495). In the paper's order:
  1. Config: every hyperparameter, named by its symbol in the paper; the settings beyond it at its end.
  2. Environments (envs.py). 3. Networks: actor pi(s, g) and critic Q(s, g, a). 4. The normaliser.
  5. Replay buffer R of whole episodes; HER relabels goals when a minibatch is sampled.
  6. Demonstrations (Section IV-A): a second buffer R_D and the mixed minibatch of N rows, N_D from R_D.
  7. Losses: the critic's Bellman error, the actor's -J, the BC loss (IV-B), the Q-filter (IV-C).
  8. The update step and the target networks.  9. Rollouts, resets to demo states (IV-D), evaluation.
 10. Not the paper: the training loop of HER's code, logging and checkpoints (files in runlog.py).

Equations, in the paper's notation (s includes the goal g):
  critic  y = r + gamma * Q'(s', pi'(s')),  clipped to [r_min/(1-gamma), 0];  L_Q = mean (Q(s,a) - y)^2
  actor   lambda1 * grad J  -  lambda2 * grad L_BC,   J = E[Q(s, pi(s))]                   (Section IV-B)
          L_BC = sum_{i=1..N_D} || pi(s_i) - a_i ||^2 * 1[Q(s_i, a_i) > Q(s_i, pi(s_i))]    (IV-B, IV-C)
  resets  with probability reset_prob a training episode starts in a state s_i of a demonstration,
          with that demonstration's final achieved goal as its goal                          (IV-D)

The deviations and the choices the paper leaves open are in docs/deviations.md; each is cited where coded.
Run: python oe.py (the paper's method on FetchPickAndPlace); python oe.py --recipes; python oe.py --help.
"""
from __future__ import annotations

import copy
import dataclasses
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
from demo_file import set_sim_state, sim_state_shapes
from distributed import allreduce_grads, allreduce_sum, barrier, broadcast_parameters, gather_to_first, world
from envs import achieved_goal_in_observation, env_dims, env_id, goal_reward_fn, make_env, min_reward
from errors import UsageError
from hardware import native_bf16_matmuls
from runlog import (CHECKPOINT, _progress, check_finite, epoch_row, epoch_summary, load_run_state, log_tensorboard,
                    run_state, save_checkpoint, start_run_dir, tensorboard_writer, write_logs)

# == 1. Config =====================================================================================

def F(default, help):
    """A config field with its --help text (the paper symbol and where the value comes from)."""
    return field(default=default, metadata={"help": help})


def B(default, help):
    """A setting beyond the paper: its default is the paper's form (off), its --help says so."""
    return field(default=default, metadata={"help": "beyond the paper: " + help, "beyond": True})


@dataclass
class Config:
    # task
    env: str = F("FetchPickAndPlace", "BitFlip, FetchReach, FetchPush, FetchSlide, FetchPickAndPlace, FetchStack1..6")
    n_bits: int = F(10, "n, BitFlip's number of bits and horizon")
    discrete_bitflip: bool = F(True, "BitFlip's action one of n+1, learnt by DQN (HER paper); else a vector for DDPG")
    reward: str = F("sparse", "FetchStack's reward: sparse (0 when all blocks are placed, else -1) or step")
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
    polyak: float = F(0.95, "tau: target <- tau*target + (1-tau)*main after each cycle (HER: 0.95)")
    batch_size: int | None = F(None, "N, minibatch rows (None: 256 without demos as in HER, 1024 with, the paper)")
    buffer_size: int = F(1_000_000, "|R|, transitions kept in the agent's replay buffer (HER: 1e6)")
    action_l2: float = F(1.0, "weight of the L2 penalty on the actor's actions (HER: 1.0)")
    random_eps: float | None = F(None, "probability of a uniform random action (None: 0.3 HER, 0.1 with demos)")
    noise_eps: float | None = F(None, "std of Gaussian action noise (None: 0.2 HER, 0.1 with demos)")
    clip_obs: float = F(200.0, "raw observations and goals are clipped to +-this (HER: 200)")
    norm_clip: float = F(5.0, "normalised inputs are clipped to +-this (HER: 5)")
    norm_eps: float = F(0.01, "lower bound of the normaliser's std (HER: 0.01)")
    # HER
    her: bool = F(True, "relabel goals with Hindsight Experience Replay")
    her_strategy: str = F("final", "final (the paper's: the episode's last achieved goal) or future")
    her_k: int = F(4, "k: a row is relabelled with probability k/(k+1) (HER: 4)")
    # demonstrations, Section IV
    demos: str = F("auto", "a demo .npz, minari:NAME, auto (cached scripted demos where a demonstrator exists) or none")
    n_demos: int = F(100, "demonstration episodes to use (paper: 100)")
    demo_rows: int = F(128, "N_D, rows of each minibatch taken from the demo buffer R_D (paper: 128)")
    lambda1: float | None = F(None, "lambda1, weight of the RL term grad J (None: 0.001 with demos, 1 without)")
    lambda2: float | None = F(None, "lambda2, weight of grad L_BC (None: 1/N_D, as in baselines)")
    bc: bool = F(True, "behaviour-cloning loss on the demo rows (Section IV-B)")
    qfilter: bool = F(True, "Q-filter: BC only where Q(s,a_demo) > Q(s,pi(s)) (Section IV-C)")
    resets: bool = F(True, "start some training episodes from demonstration states (Section IV-D)")
    bc_only: bool = F(False, "behaviour cloning alone (the paper's BC baseline): no critic, reward, filter or resets")
    reset_prob: float = F(0.25, "probability of a demo-state reset per training episode (our choice)")
    # run
    run_dir: str = F("", "where logs and checkpoints go ('': runs/<env>-<method>-s<seed>)")
    torch_threads: int = F(1, "torch threads per process (1: small MLPs gain little, and runs share the cores)")
    precision: str = F("fp32", "fp32; bf16 (the hidden layers' matmuls); auto: bf16 where the CPU has it "
                       "natively (decided when the run starts; a resume keeps it)")
    device: str = F("cpu", "torch device of the networks and minibatches: cpu, cuda or auto; acting stays on the CPU")
    progress: bool = F(True, "show a progress bar")
    # beyond the paper: each a flag of its own, whose default (off) is the paper's form
    qfilter_margin: float = B(0.0, "widen the Q-filter: drop a demo action only where Q(s, pi) wins by > this many "
                              "RMS Bellman errors of the critic")
    actor_weight_decay: float = B(0.0, "the actor's AdamW weight decay (0: the paper's Adam)")
    target_noise: float = B(0.0, "TD3's target policy smoothing: std of the noise on pi'(s') in the critic's y")
    goal_relative: bool = B(False, "the networks also see g - achieved goal (read from o): where each object must go")
    norm_demos_only: bool = B(False, "the normaliser fitted to the demonstrations alone, not the agent's episodes too")
    demo_hindsight: bool = B(False, "every R_D row's goal relabelled by HER's strategy (the paper: k/(k+1) of them)")
    test_target_policy: bool = B(False, "test the Polyak-averaged target actor too, every epoch")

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

    @property
    def demo_relabelling(self) -> tuple[str, float]:
        """(strategy, k) of R_D's rows: R's, or under --demo-hindsight HER's strategy for every row (k = inf),
        BC alone's rows too."""
        return (self.her_strategy, math.inf) if self.demo_hindsight else (self.strategy, self.her_k)

    def resolved(self) -> "Config":
        """Fill the None defaults, which differ between HER alone and the paper's method, and resolve 'auto'
        precision."""
        d = self.uses_demos
        return dataclasses.replace(
            self,
            qfilter=self.qfilter and not self.bc_only,      # BC alone has no critic to filter with
            resets=self.resets and not self.bc_only,
            batch_size=self.batch_size or (1024 if d else 256),
            random_eps=self.random_eps if self.random_eps is not None else (0.1 if d else 0.3),
            noise_eps=self.noise_eps if self.noise_eps is not None else (0.1 if d else 0.2),
            lambda1=self.lambda1 if self.lambda1 is not None else (0.001 if d else 1.0),
            lambda2=self.lambda2 if self.lambda2 is not None else 1.0 / self.demo_rows,
            # 'auto' decided once, by the machine a run starts on, and saved so: a resume elsewhere keeps it
            precision="bf16" if self.bf16 else "fp32")


# == 2. Environments: envs.py, by short name (make_env), with r_min and the sizes of o, g, u and T ===

# == 3. Networks: pi(s, g) -> a in [-1, 1]^|A|, and Q(s, g, a) =====================================

def mlp(n_in: int, n_out: int, hidden: int, layers: int) -> nn.Sequential:
    sizes = [n_in] + [hidden] * layers
    hidden_layers = [m for a, b in zip(sizes[:-1], sizes[1:]) for m in (nn.Linear(a, b), nn.ReLU(inplace=True))]
    return nn.Sequential(*hidden_layers, nn.Linear(sizes[-1], n_out))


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


# == 4. Normaliser =================================================================================

class Normalizer:
    """Running mean and std of a vector input; x -> clip((x - mean) / std, -norm_clip, norm_clip). It keeps
    sums rather than means so that statistics from several workers add up exactly."""

    def __init__(self, size: int, eps: float, clip: float, device: torch.device = torch.device("cpu")):
        self.eps, self.clip, self.device = eps, clip, device
        self.sum, self.sumsq, self.count = np.zeros(size, np.float64), np.zeros(size, np.float64), 0
        self.mean, self.std = np.zeros(size, np.float32), np.ones(size, np.float32)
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

    def state_dict(self) -> dict:
        return {"sum": torch.from_numpy(self.sum), "sumsq": torch.from_numpy(self.sumsq), "count": self.count}

    def load_state_dict(self, d: dict):
        self.sum, self.sumsq, self.count = d["sum"].numpy().copy(), d["sumsq"].numpy().copy(), int(d["count"])
        self._refresh()


# == 5. Replay buffer of whole episodes, and HER relabelling at sample time ========================

class EpisodeBuffer:
    """Whole episodes in arrays: o, ag of shape (E, T+1, .) and g, u of shape (E, T, .), kept whole because
    HER needs each transition's later achieved goals; when full, the oldest are overwritten (FIFO)."""

    KEYS_T1 = ("o", "ag")   # one more entry than actions: the state after the last action
    KEYS_T = ("g", "u")

    def __init__(self, max_episodes: int, dims: dict):
        T = dims["T"]
        self.max_episodes = max_episodes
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


def sample_her_transitions(data: dict, n_episodes: int, n: int, strategy: str, k: float, reward_fn,
                           rng: np.random.Generator) -> dict:
    """n transitions (o, g, u, o2, r) uniformly from the first n_episodes episodes of `data`. With strategy
    final or future, each row's goal is replaced with probability k/(k+1) (k = inf: every row's) by an
    achieved goal of its own episode (HER, Section 3.3), and the reward recomputed by the env's own
    compute_reward: r = r(ag', g), ag' the goal achieved after the step. Strategy 'none' keeps every goal
    (plain DDPG)."""
    T = data["u"].shape[1]
    ep = rng.integers(0, n_episodes, n)
    t = rng.integers(0, T, n)
    g = data["g"][ep, t]                                      # (n, |g|), a copy
    if strategy != "none":
        relabel = rng.random(n) < (1.0 if math.isinf(k) else k / (k + 1.0))
        t_goal = her_goal_index(t[relabel], T, strategy, rng)
        g[relabel] = data["ag"][ep[relabel], t_goal]
    batch = {"o": data["o"][ep, t], "g": g, "u": data["u"][ep, t], "o2": data["o"][ep, t + 1]}
    if reward_fn is not None:                                 # BC alone reads no reward
        batch["r"] = np.asarray(reward_fn(data["ag"][ep, t + 1], g), np.float32)
    return batch


# == 6. Demonstrations (Section IV-A): the demo buffer R_D and the mixed minibatch =================

def demos_for_run(cfg: Config, dims: dict, rank: int = 0, world: int = 1, state_shapes: dict | None = None):
    """This worker's share of the first n_demos demonstrations of cfg.demos ('auto': the cached scripted
    ones, which `python oe.py` makes on first use), checked against the env (demo_file.for_run)."""
    try:
        return demo_file.for_run(cfg.demos, env_id(cfg.env), dims, cfg.n_demos, cfg.resets, rank, world, state_shapes)
    except demo_file.DemoFileError as e:
        raise UsageError(str(e)) from None


def demo_buffer(demos, dims: dict) -> EpisodeBuffer:
    """R_D: the demonstrations, in the same format as the agent's buffer R, stored once."""
    buf = EpisodeBuffer(len(demos.u), dims)
    buf.store({"o": demos.o, "ag": demos.ag, "g": demos.g, "u": demos.u})
    return buf


def sample_minibatch(cfg: Config, buffer: EpisodeBuffer, demo_buf: EpisodeBuffer | None, reward_fn,
                     rng: np.random.Generator) -> dict:
    """N rows: N - N_D from R and N_D from R_D when demos are used, else N from R; `is_demo` marks the
    demo rows (the last N_D), the only rows the BC loss and the Q-filter look at."""
    n_demo = cfg.demo_rows if demo_buf is not None else 0
    parts = [buffer.sample(cfg.batch_size - n_demo, cfg.strategy, cfg.her_k, reward_fn, rng)]
    if n_demo:
        parts.append(demo_buf.sample(n_demo, *cfg.demo_relabelling, reward_fn, rng))
    batch = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    batch["is_demo"] = np.arange(cfg.batch_size) >= cfg.batch_size - n_demo
    return batch


# == 7. Losses =====================================================================================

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
    """L_BC = sum_i ||pi(s_i) - a_i||^2 over the demo rows i where keep (the Q-filter's mask) is true (IV-B)."""
    return torch.sum(torch.square(pi - a).sum(-1) * keep)


def actor_loss(q_pi: torch.Tensor, pi: torch.Tensor, l_bc: torch.Tensor, cfg: Config) -> torch.Tensor:
    """The actor follows lambda1 * grad J - lambda2 * grad L_BC (Section IV-B), i.e. it minimises

        lambda1 * (-mean Q(s, pi(s)) + action_l2 * mean pi^2)  +  lambda2 * L_BC.

    One expression for every variant: without demos l_bc is 0, and --no-bc drops only its term.
    """
    l_rl = -q_pi.mean() + cfg.action_l2 * torch.square(pi).mean()
    return cfg.lambda1 * l_rl + (cfg.lambda2 * l_bc if cfg.bc else 0.0)


# == 8. The agent: acting, the update step, the target networks ====================================

def update_stats(l_q, l_pi, q_pi, q_demo, l_bc, keep, d: slice) -> dict:
    """What an update logs: the losses and Q, and on the demo rows the mean BC loss, the fraction the
    Q-filter keeps, and Q of the demonstrator's and of the actor's actions."""
    stats = {"critic_loss": l_q.item(), "actor_loss": l_pi.item(), "q_pi": q_pi.mean().item()}
    if len(keep):
        stats.update(bc_loss=l_bc.item() / len(keep), qfilter_accept=keep.float().mean().item(),
                     q_demo=q_demo.mean().item(), q_pi_demo=q_pi[d].mean().item())
    return stats


TARGET_NOISE_CLIP = 2.5          # --target-noise's eps is clipped to +-2.5 sigma: TD3's 0.5 for its sigma 0.2


class Agent:
    def __init__(self, cfg: Config, dims: dict, r_min: float, ag_in_o: slice | None = None):
        self.init_inputs(cfg, dims, r_min, ag_in_o)
        n_in, device = self.n_inputs(dims), self.device
        self.actor = Actor(n_in, dims["u"], cfg.hidden, cfg.layers).to(device)
        self.critic = Critic(n_in, dims["u"], cfg.hidden, cfg.layers).to(device)
        self.actor_targ, self.critic_targ = (copy.deepcopy(n).requires_grad_(False) for n in (self.actor, self.critic))
        # fused Adam: one kernel for all of a net's parameters instead of several ops per tensor
        decay = {"weight_decay": cfg.actor_weight_decay} if cfg.actor_weight_decay else {}    # 0: the paper's Adam
        self.actor_opt = (torch.optim.AdamW if decay else torch.optim.Adam)(
            self.actor.parameters(), lr=cfg.lr_actor, fused=True, **decay)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr_critic, fused=True)
        self.refresh_acting_weights()

    def init_inputs(self, cfg: Config, dims: dict, r_min: float, ag_in_o: slice | None = None):
        """What every agent has: its config and device, the return clip and the normalisers of o and g;
        with cfg.goal_relative, ag_in_o: where o holds the achieved goal (envs.achieved_goal_in_observation)."""
        if cfg.goal_relative and ag_in_o is None:
            raise UsageError("--goal-relative needs to know where the observation holds the achieved goal")
        self.cfg, self.device = cfg, cfg.torch_device
        self.ag_in_o = ag_in_o if cfg.goal_relative else None
        # every true return lies in [r_min/(1-gamma), 0], so the critic's targets are clipped to it
        self.clip_return = -r_min / (1.0 - cfg.gamma)
        self.o_norm = Normalizer(dims["o"], cfg.norm_eps, cfg.norm_clip, self.device)
        self.g_norm = Normalizer(dims["g"], cfg.norm_eps, cfg.norm_clip, self.device)

    def refresh_acting_weights(self):
        """(W^T, b) per layer in numpy of the acting network and of its target, for Agent.act. On the CPU
        they are views sharing the parameters' memory (the optimiser, the Polyak step and load_state_dict
        update in place, so they are always current); on another device, copies, refreshed after every
        optimisation phase."""
        self._acting_layers, self._target_acting_layers = (
            [(m.weight.detach().cpu().numpy().T, m.bias.detach().cpu().numpy())
             for m in net if isinstance(m, nn.Linear)] for net in (self.acting_net(), self.acting_net(target=True)))

    def acting_net(self, target: bool = False) -> nn.Sequential:
        return (self.actor_targ if target else self.actor).net

    def target_policy(self) -> "Agent":
        """This agent acting with its target network theta', the Polyak average the critic's targets use
        (beyond the paper: --test-target-policy, --play --target-policy). It trails theta by about
        1 / (1 - polyak) cycles, smoothing the last updates' swings. A shallow copy: it only acts."""
        policy = copy.copy(self)
        policy._acting_layers = self._target_acting_layers
        return policy

    def autocast(self):
        """The optimisation step's precision: bf16 autocast of the hidden layers' matmuls, or nothing."""
        return torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.cfg.bf16)

    def tensor(self, x: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(x, device=self.device)

    def n_inputs(self, dims: dict) -> int:
        return dims["o"] + dims["g"] * (2 if self.ag_in_o is not None else 1)

    def inputs(self, o: np.ndarray, g: np.ndarray) -> torch.Tensor:
        """(B, |o| + |g|): raw o and g clipped to +-clip_obs, then normalised (UVFA's s || g). With
        --goal-relative (beyond the paper) |g| more: g - ag in the goal normaliser's units, ag the achieved
        goal inside o, where each object still has to go."""
        c = self.cfg.clip_obs
        o = torch.as_tensor(np.clip(o, -c, c), dtype=torch.float32, device=self.device)
        g = torch.as_tensor(np.clip(g, -c, c), dtype=torch.float32, device=self.device)
        x = [self.o_norm(o), self.g_norm(g)]
        if self.ag_in_o is not None:
            x.append(x[1] - self.g_norm(o[:, self.ag_in_o]))
        return torch.cat(x, dim=-1)

    def update_normalizer(self, transitions: dict):
        c = self.cfg.clip_obs
        self.o_norm.update(np.clip(transitions["o"], -c, c))
        self.g_norm.update(np.clip(transitions["g"], -c, c))

    def acting_forward(self, o: np.ndarray, g: np.ndarray) -> np.ndarray:
        """The acting network's output (before the actor's tanh) for a few envs: Agent.inputs, then the
        layers in numpy on views of the parameters (at such batches cheaper than torch's dispatch)."""
        x = self.inputs(o, g).cpu().numpy()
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

    def update(self, batch: dict) -> dict:
        """One DDPG step on a minibatch: the critic on L_Q, then the actor on lambda1 J - lambda2 L_BC over
        the demo rows the Q-filter keeps (Section IV-B, IV-C). The demo rows are the batch's last N_D."""
        x, x2 = self.inputs(batch["o"], batch["g"]), self.inputs(batch["o2"], batch["g"])
        a, r = self.tensor(batch["u"]), self.tensor(batch["r"])
        d = slice(len(a) - int(batch["is_demo"].sum()), None)
        y = self.bellman_target(x2, r)
        with self.autocast():
            q_sa = self.critic(x, a)
            l_q = critic_loss(q_sa, y)
        self.step(self.critic, self.critic_opt, l_q)

        self.critic.requires_grad_(False)       # the actor's loss moves the actor only
        with self.autocast():
            pi = self.actor(x)
            q_pi, q_demo = self.q_pi_and_q_demo(x, pi, a, d)
        keep = self.q_filter(q_demo, q_pi[d].detach(), q_sa[d].detach(), y[d])
        l_bc = bc_loss(pi[d], a[d], keep)
        l_pi = actor_loss(q_pi, pi, l_bc, self.cfg)
        self.step(self.actor, self.actor_opt, l_pi)
        self.critic.requires_grad_(True)
        return update_stats(l_q, l_pi, q_pi, q_demo, l_bc, keep, d)

    def q_pi_and_q_demo(self, x: torch.Tensor, pi: torch.Tensor, a: torch.Tensor, d: slice) -> tuple:
        """Q(s, pi(s)) on every row, and Q(s_i, a_i) on the demo rows d (detached: only the filter reads
        it), in one pass of the critic."""
        q = self.critic(torch.cat([x, x[d]]), torch.cat([pi, a[d]]))
        return q[:len(x)], q[len(x):].detach()

    def q_filter(self, q_demo: torch.Tensor, q_pi_demo: torch.Tensor, q_sa_demo: torch.Tensor,
                 y_demo: torch.Tensor) -> torch.Tensor:
        """The demo rows whose BC term is kept: the Q-filter (IV-C), or all of them with --no-qfilter;
        --qfilter-margin k widens it by k sigma_D, sigma_D the RMS Bellman error of the pre-step critic
        (Q(s_i, a_i) against y_i) on the demo rows."""
        if not self.cfg.qfilter:
            return torch.ones_like(q_demo, dtype=torch.bool)
        k = self.cfg.qfilter_margin
        return q_filter_mask(q_demo, q_pi_demo, k * critic_loss(q_sa_demo, y_demo).sqrt() if k else 0.0)

    @staticmethod
    def step(net: nn.Module, opt: torch.optim.Optimizer, loss: torch.Tensor):
        """One Adam step of net on loss, its gradient averaged over the workers first."""
        opt.zero_grad(set_to_none=True)
        loss.backward()
        allreduce_grads(net)
        opt.step()

    @torch.no_grad()
    def bellman_target(self, x2: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
        """The critic's regression target y = r + gamma * Q'(s', pi'(s')), from the target networks
        (their hidden layers in bf16 under --precision bf16; Q' and y in fp32). Beyond the paper
        (--target-noise sigma, TD3's target policy smoothing): y = r + gamma * Q'(s', clip(pi'(s') + eps, -1, 1)),
        eps ~ N(0, sigma^2) clipped to +-TARGET_NOISE_CLIP sigma, so that the critic is fitted to be smooth
        in the action around the policy's, where the actor follows its gradient."""
        with self.autocast():
            a2 = self.actor_targ(x2)
            if self.cfg.target_noise:
                # drawn on the CPU from torch's generator, whose state the checkpoint keeps, on any device
                sigma = self.cfg.target_noise
                eps = torch.randn(a2.shape).clamp(-TARGET_NOISE_CLIP, TARGET_NOISE_CLIP).to(a2.device) * sigma
                a2 = (a2 + eps).clamp(-1.0, 1.0)
            q_next = self.critic_targ(x2, a2)
        return critic_target(r, q_next, self.cfg.gamma, self.clip_return)

    def update_bc(self, batch: dict) -> dict:
        """Behaviour cloning alone, the paper's BC baseline: the actor minimises lambda2 * L_BC over
        demo rows only (every row kept); no critic, no reward."""
        x, a = self.inputs(batch["o"], batch["g"]), self.tensor(batch["u"])
        with self.autocast():
            pi = self.actor(x)
        l_bc = bc_loss(pi, a, torch.ones(len(a), dtype=torch.bool, device=self.device))
        loss = self.cfg.lambda2 * l_bc
        self.step(self.actor, self.actor_opt, loss)
        return {"actor_loss": loss.item(), "bc_loss": l_bc.item() / len(a)}

    @torch.no_grad()
    def update_targets(self, trained: tuple = ()):
        """theta' <- polyak * theta' + (1 - polyak) * theta, once per cycle (HER code), for the networks
        named in `trained` (default: every one that has a target)."""
        for name in trained or self.NETWORKS[:len(self.NETWORKS) // 2]:
            net, targ = getattr(self, name), getattr(self, name + "_targ")
            for p, p_targ in zip(net.parameters(), targ.parameters()):
                p_targ.mul_(self.cfg.polyak).add_(p, alpha=1.0 - self.cfg.polyak)

    NETWORKS = ("actor", "critic", "actor_targ", "critic_targ")
    OPTIMISERS = ("actor_opt", "critic_opt")
    POLICY = ("actor", "actor_targ")        # what acts (theta and theta'): all that a policy file keeps

    def state_dict(self) -> dict:
        return {name: getattr(self, name).state_dict() for name in self.NETWORKS + self.OPTIMISERS + ("o_norm", "g_norm")}

    def load_state_dict(self, d: dict):
        for name, sd in d.items():
            getattr(self, name).load_state_dict(sd)
        self.refresh_acting_weights()


class DQNAgent(Agent):
    """DQN with HER for discrete actions, as the HER paper learnt bit-flipping: Q(s, g) has one output per
    action, y = r + gamma * max_a' Q'(s', a'); the same normaliser, buffer, relabelling and loop; no actor."""

    NETWORKS = ("q", "q_targ")
    OPTIMISERS = ("q_opt",)
    POLICY = ("q", "q_targ")

    def __init__(self, cfg: Config, dims: dict, r_min: float, ag_in_o: slice | None = None):
        self.init_inputs(cfg, dims, r_min, ag_in_o)
        self.q = mlp(self.n_inputs(dims), dims["n_actions"], cfg.hidden, cfg.layers).to(self.device)
        self.q_targ = copy.deepcopy(self.q).requires_grad_(False)
        self.q_opt = torch.optim.Adam(self.q.parameters(), lr=cfg.lr_critic, fused=True)
        self.refresh_acting_weights()

    def acting_net(self, target: bool = False) -> nn.Sequential:
        return self.q_targ if target else self.q

    def act(self, o: np.ndarray, g: np.ndarray, explore: bool, rng: np.random.Generator) -> np.ndarray:
        """argmax_a Q(s, g, a) per env, stored as the action's index; exploring, with probability
        random_eps a uniform random action instead (epsilon-greedy)."""
        q = self.acting_forward(o, g)
        a = q.argmax(-1)
        if explore:
            random = rng.random(len(a)) < self.cfg.random_eps
            a[random] = rng.integers(0, q.shape[1], int(random.sum()))
        return a[:, None].astype(np.float32)

    def update(self, batch: dict) -> dict:
        """One DQN step: L_Q = mean (Q(s, g, a) - y)^2, y = r + gamma * max_a' Q'(s', g, a')."""
        x, x2 = self.inputs(batch["o"], batch["g"]), self.inputs(batch["o2"], batch["g"])
        a, r = self.tensor(batch["u"][:, 0]).long(), self.tensor(batch["r"])
        with torch.no_grad(), self.autocast():
            q_next = mlp_forward(self.q_targ, x2)
        y = dqn_target(r, q_next, self.cfg.gamma, self.clip_return)
        with self.autocast():
            q = mlp_forward(self.q, x).gather(1, a[:, None]).squeeze(1)
        l_q = critic_loss(q, y)
        self.step(self.q, self.q_opt, l_q)
        return {"critic_loss": l_q.item(), "q_pi": q.mean().item()}


def agent_class(dims: dict) -> type:
    """DDPG for continuous actions, DQN for discrete ones: chosen by the env's action space."""
    return DQNAgent if "n_actions" in dims else Agent


# == 9. Rollouts, resets to demonstration states (Section IV-D), evaluation ========================

def reset_to_demo_state(env: gym.Env, demos, rng: np.random.Generator) -> dict:
    """Section IV-D: sample a demonstration D = (s_0, a_0, ..., s_T), a state s_i of it, restart the
    simulator in s_i, and make D's final achieved goal the episode's goal. Returns the observation."""
    d = int(rng.integers(len(demos.u)))
    i = int(rng.integers(demos.u.shape[1]))
    return set_sim_state(env, demos.state_at(d, i), goal=demos.ag[d, -1])


def rollout(envs: list, agent: Agent, dims: dict, rng: np.random.Generator, explore: bool,
            demos=None, reset_prob: float = 0.0) -> tuple[dict, dict]:
    """One episode in each env, stepped in lockstep with one batched actor call per step: the episodes
    in the buffer's layout and their statistics (final success, demo resets, first step of success)."""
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


def evaluate(envs: list, agent: Agent, dims: dict, n_episodes: int, rng: np.random.Generator) -> float:
    """Test success rate of the deterministic policy (no noise, no resets) over n_episodes episodes,
    averaged over every worker's."""
    success = []
    while len(success) < n_episodes:
        success.extend(rollout(envs, agent, dims, rng, explore=False)[1]["success"])
    local = np.asarray(success[:n_episodes], np.float64)
    total, count = allreduce_sum(np.array([local.sum(), len(local)]))
    return float(total / count)


# == 10. Not the paper: HER's training loop, logging, checkpoints, the seeds ========================

RANK_SEED_STRIDE = 1_000_003     # worker r draws from seed + r * stride: distinct streams from one seed
ENV_SEEDS_PER_RUN = 10_000       # env seeds of run seed s start at s * this (train envs, then test envs)


class Run:
    """Everything a training run holds (runlog.run_state is what a resume needs of it)."""

    def __init__(self, cfg: Config):
        self.cfg = cfg = cfg.resolved()
        self.rank, self.world = world()
        torch.set_num_threads(cfg.torch_threads)
        torch.manual_seed(cfg.seed)                 # the same initial networks on every worker
        self.rng = np.random.default_rng(cfg.seed + RANK_SEED_STRIDE * self.rank)
        self.envs = [make_env(cfg) for _ in range(cfg.num_envs)]
        self.eval_envs = [make_env(cfg) for _ in range(cfg.num_envs)]
        # the target policy's test envs are seeded like eval_envs, so that both policies meet the same
        # initial states, and have envs of their own, so that training and the actor's test are untouched
        self.target_test_envs = [make_env(cfg) for _ in range(cfg.num_envs if cfg.test_target_policy else 0)]
        first_env_seed = cfg.seed * ENV_SEEDS_PER_RUN + self.rank * 2 * cfg.num_envs
        for i, env in enumerate(self.envs + self.eval_envs):
            env.reset(seed=first_env_seed + i)      # seeds each env's own generator once
        for i, env in enumerate(self.target_test_envs):
            env.reset(seed=first_env_seed + cfg.num_envs + i)
        self.dims = env_dims(self.envs[0])
        self.reward_fn = goal_reward_fn(self.envs[0])
        ag_in_o = achieved_goal_in_observation(make_env(cfg)) if cfg.goal_relative else None   # a fresh env:
        self.agent = agent_class(self.dims)(cfg, self.dims, min_reward(self.envs[0]), ag_in_o)   # the run's: unstepped
        broadcast_parameters(*(getattr(self.agent, name) for name in self.agent.NETWORKS))
        self.buffer = EpisodeBuffer(max(1, cfg.buffer_size // self.dims["T"]), self.dims)
        self.demos, self.demo_buf = None, None
        if cfg.uses_demos:
            self.demos = demos_for_run(cfg, self.dims, self.rank, self.world, sim_state_shapes(self.envs[0]))
            self.demo_buf = demo_buffer(self.demos, self.dims)
            self.agent.update_normalizer(self.demo_buf.sample(
                self.demo_buf.size * self.dims["T"], *cfg.demo_relabelling, self.reward_fn, self.rng))
        self.epoch, self.env_steps, self.optim_steps, self.history = 0, 0, 0, []
        self.env_id = env_id(cfg.env)

    def train_epoch(self) -> dict:
        """cfg.cycles cycles, then the test episodes; the epoch's row of progress.csv."""
        t0, steps0, stats, episodes = time.time(), self.env_steps, [], []
        for _ in _progress(range(self.cfg.cycles), f"epoch {self.epoch + 1}/{self.cfg.epochs}", self.cfg.progress):
            episodes.append(self.train_cycle(stats))
        test_success = evaluate(self.eval_envs, self.agent, self.dims, self.cfg.test_episodes, self.rng)
        target_success = evaluate(self.target_test_envs, self.agent.target_policy(), self.dims,
                                  self.cfg.test_episodes, self.rng) if self.target_test_envs else float("nan")
        self.epoch += 1
        return epoch_row(self, stats, episodes, (test_success, target_success), time.time() - t0,
                         self.env_steps - steps0)

    def train_cycle(self, stats: list) -> dict:
        """One cycle of HER's loop: an episode per env (some from demo states), stored and seen by the
        normaliser, then optim_steps updates and the target networks' step. Returns the episodes' stats."""
        cfg, dims = self.cfg, self.dims
        ep, ep_stats = rollout(self.envs, self.agent, dims, self.rng, explore=True, demos=self.demos,
                               reset_prob=cfg.reset_prob if cfg.resets else 0.0)
        self.env_steps += len(self.envs) * dims["T"] * self.world      # every worker's steps
        if cfg.bc_only:       # BC alone learns from the demos only: its own episodes are not kept
            for _ in range(cfg.optim_steps):
                stats.append(self.agent.update_bc(self.demo_buf.sample(cfg.demo_rows, *cfg.demo_relabelling, None,
                                                                       self.rng)))
                self.optim_steps += 1
            self.agent.update_targets(("actor",))     # a Polyak average of the actor, as DDPG keeps: its target policy
            self.agent.refresh_acting_weights()
            return ep_stats
        self.buffer.store(ep)
        # the normaliser sees the new episodes' transitions, relabelled as training will see them (HER code);
        # --norm-demos-only keeps the demos' statistics of Run.__init__
        if not cfg.norm_demos_only:
            self.agent.update_normalizer(sample_her_transitions(
                ep, len(self.envs), len(self.envs) * dims["T"], cfg.strategy, cfg.her_k, self.reward_fn, self.rng))
        for _ in range(cfg.optim_steps):
            stats.append(self.agent.update(sample_minibatch(cfg, self.buffer, self.demo_buf, self.reward_fn, self.rng)))
            self.optim_steps += 1
        self.agent.update_targets()
        self.agent.refresh_acting_weights()
        return ep_stats



def train(cfg: Config, resume: dict | None = None) -> Run:
    """Train for cfg.epochs epochs, logging and checkpointing after each; resume from a checkpoint dict."""
    run = Run(cfg)
    cfg = run.cfg
    writer = run.rank == 0                          # only rank 0 logs and checkpoints
    if resume is not None:
        load_run_state(run, resume)
    elif writer:
        start_run_dir(run)
    tensorboard = tensorboard_writer(run) if writer else None
    while run.epoch < cfg.epochs:
        row = run.train_epoch()
        check_finite(run, row)
        state = run_state(run, gather_to_first)     # exactly what a resume needs; every worker's buffer gathered
        if writer:
            print(epoch_summary(row, cfg.epochs), flush=True)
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
    sys.modules["oe"] = sys.modules[__name__]   # cli.py's `import oe` gets this very module: it runs once
    import cli
    sys.exit(cli.cli())
