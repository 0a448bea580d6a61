"""Where the time goes: physics, env, rollout loop, optimisation step, full training; and peak memory.

    python benchmark.py --env FetchPickAndPlace            # the paper's method (demos, batch 1024)
    python benchmark.py --env FetchPush --demos none       # HER alone (batch 256)
    python benchmark.py --env FetchPush --out results/benchmark.md

Rows, each as steps/s and as a ratio to the physics floor:
  (a) physics floor: raw mujoco.mj_step x the env's substeps (what one env step must cost at least)
  (b) the env through Gymnasium (gym.make, wrappers included), random actions
  (c) oe.py's rollout loop without optimisation (batched actor, exploration noise, recording)
  (d) full training at the configured ratio of optimisation steps to env steps
  (e) one optimisation step of oe.py at batch 256 and at batch 1024 (with demo rows when demos are on)
Any flag of oe.py's Config is accepted (e.g. --num-envs, --hidden, --torch-threads).
"""
from __future__ import annotations

import dataclasses
import platform
import resource
import sys
import time

import mujoco
import numpy as np
import torch

import oe


def rate(fn, n: int, min_seconds: float) -> float:
    """Calls per second of fn(), repeated in rounds of n until min_seconds have passed."""
    fn()                                              # warm-up
    calls, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < min_seconds:
        for _ in range(n):
            fn()
        calls += n
    return calls / (time.perf_counter() - t0)


def physics_and_env_rates(env, seconds: float) -> tuple[float | None, float]:
    """(mj_step x substeps per second, env steps per second through Gymnasium), on the very same states:
    each env step with a random action is timed, then replayed from the state before it (with the
    controls the env set) as raw physics alone and timed again."""
    u = env.unwrapped
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    if not hasattr(u, "model"):
        return None, gym_env_rate(env, seconds)
    m, d, substeps = u.model, u.data, u.n_substeps
    which = mujoco.mjtState.mjSTATE_PHYSICS | mujoco.mjtState.mjSTATE_WARMSTART
    before, after = (np.empty(mujoco.mj_stateSize(m, which)) for _ in range(2))
    steps, physics_s, env_s = 0, 0.0, 0.0
    while env_s < seconds:
        action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
        mujoco.mj_getState(m, d, before, which)
        t0 = time.perf_counter()
        env.step(action)
        env_s += time.perf_counter() - t0
        mujoco.mj_getState(m, d, after, which)
        mujoco.mj_setState(m, d, before, which)
        t0 = time.perf_counter()
        mujoco.mj_step(m, d, nstep=substeps)
        physics_s += time.perf_counter() - t0
        mujoco.mj_setState(m, d, after, which)
        steps += 1
        if steps % env.spec.max_episode_steps == 0:
            env.reset()
    return steps / physics_s, steps / env_s


def gym_env_rate(env, seconds: float) -> float:
    """Env steps per second through Gymnasium (wrappers included), random actions, as physics_floor."""
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (1000,) + env.action_space.shape).astype(np.float32)
    i = [0]

    def step():
        i[0] += 1
        if i[0] % env.spec.max_episode_steps == 0:
            env.reset()
        env.step(actions[i[0] % 1000])
    return rate(step, 50, seconds)


def measure(cfg: oe.Config, seconds: float) -> list[tuple[str, float | None]]:
    run = oe.Run(cfg)
    cfg, dims = run.cfg, run.dims
    env = oe.make_env(cfg)
    steps_per_rollout = len(run.envs) * dims["T"]
    physics, env_rate = physics_and_env_rates(env, seconds)
    rows = [("(a) physics floor (mj_step x substeps)", physics), ("(b) env step through Gymnasium", env_rate)]

    def one_rollout():
        ep, _ = oe.rollout(run.envs, run.agent, dims, run.rng, explore=True, demos=run.demos,
                           reset_prob=cfg.reset_prob if (cfg.resets and run.demos is not None) else 0.0)
        run.buffer.store(ep)
    rows.append(("(c) oe.py rollout loop, no optimisation", rate(one_rollout, 1, seconds) * steps_per_rollout))

    def train_cycle():
        one_rollout()
        for _ in range(cfg.optim_steps):
            run.agent.update(oe.sample_minibatch(cfg, run.buffer, run.demo_buf, run.reward_fn, run.rng))
        run.agent.update_targets()
    rows.append((f"(d) training, {cfg.optim_steps} optim steps per {steps_per_rollout} env steps",
                 rate(train_cycle, 1, 2 * seconds) * steps_per_rollout))

    for batch_size in (256, 1024):
        c = dataclasses.replace(cfg, batch_size=batch_size)
        batch = oe.sample_minibatch(c, run.buffer, run.demo_buf, run.reward_fn, run.rng)
        label = f"(e) one optimisation step, batch {batch_size}" + (", with demo rows" if run.demo_buf else "")
        rows.append((label, rate(lambda b=batch: run.agent.update(b), 5, seconds)))
        floor = plain_ddpg_update(dims["o"] + dims["g"], dims["u"], cfg.hidden, cfg.layers, batch_size)
        rows.append((f"    plain eager-PyTorch DDPG update, batch {batch_size}", rate(floor, 5, seconds)))
    return rows


def plain_ddpg_update(n_in: int, n_act: int, hidden: int, layers: int, batch_size: int):
    """The floor for one optimisation step: a plain eager-PyTorch DDPG update of the same size (target
    actor and critic forward, critic step, actor step through the critic), nothing else."""
    actor, critic = oe.mlp(n_in, n_act, hidden, layers), oe.mlp(n_in + n_act, 1, hidden, layers)
    actor_t, critic_t = oe.mlp(n_in, n_act, hidden, layers), oe.mlp(n_in + n_act, 1, hidden, layers)
    opt_a, opt_c = torch.optim.Adam(actor.parameters()), torch.optim.Adam(critic.parameters())
    x, x2 = torch.randn(batch_size, n_in), torch.randn(batch_size, n_in)
    a, r = torch.rand(batch_size, n_act) * 2 - 1, -torch.ones(batch_size, 1)

    def update():
        with torch.no_grad():
            y = r + 0.98 * critic_t(torch.cat([x2, torch.tanh(actor_t(x2))], 1))
        loss_c = (critic(torch.cat([x, a], 1)) - y).pow(2).mean()
        opt_c.zero_grad()
        loss_c.backward()
        opt_c.step()
        loss_a = -critic(torch.cat([x, torch.tanh(actor(x))], 1)).mean()
        opt_a.zero_grad()
        loss_a.backward()
        opt_a.step()
    return update


def env_rates(names, seconds: float) -> str:
    """Step rate of each env through Gymnasium beside its physics alone (mj_step x substeps) on the same
    states; the best ratio of 3 measurements."""
    lines = ["| env | physics (mj_step x substeps) /s | env step /s | env / physics |", "|---|---:|---:|---:|"]
    for name in names:
        env = oe.make_env(oe.Config(env=name, demos="none"))
        phys, step = max((physics_and_env_rates(env, seconds) for _ in range(3)), key=lambda r: r[1] / r[0])
        lines.append(f"| {oe.env_id(name)} | {phys:,.0f} | {step:,.0f} | {step / phys:.2f} |")
    return "\n".join(lines)


def table(cfg: oe.Config, rows, floor) -> str:
    lines = [f"{oe.env_id(cfg.env)}, method {cfg.method_name()}, {cfg.num_envs} envs, torch threads "
             f"{cfg.torch_threads}; {platform.processor() or platform.machine()}, {platform.node()}, "
             f"python {platform.python_version()}, torch {torch.__version__}, mujoco {mujoco.__version__}",
             "", "| measure | per second | ratio to (a) |", "|---|---:|---:|"]
    for name, value in rows:
        ratio = f"{value / floor:.2f}" if (floor and value and name[1] in "bcd") else ""
        lines.append(f"| {name} | {value:,.0f} | {ratio} |" if value else f"| {name} | n/a | |")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    lines += ["", f"peak memory (max RSS): {peak:.0f} MiB"]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = oe.build_parser()
    p.description = __doc__.split("\n")[0]
    p.add_argument("--seconds", type=float, default=3.0, help="time per measurement")
    p.add_argument("--out", help="also write the table to this file")
    p.add_argument("--env-rates", action="store_true", help="only the step rates of FetchPickAndPlace and "
                   "FetchStack with 1, 2, 3 and 6 blocks beside their physics")
    args = p.parse_args(argv)
    if args.env_rates:
        text = env_rates(["FetchPickAndPlace", "FetchStack1", "FetchStack2", "FetchStack3", "FetchStack6"],
                         args.seconds)
        print(text)
        if args.out:
            with open(args.out, "w") as f:
                f.write(text + "\n")
        return 0
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(oe.Config) if hasattr(args, f.name)}
    given.setdefault("run_dir", "/tmp/oe-benchmark")
    cfg = oe.config_from_args(given)
    rows = measure(cfg, args.seconds)
    text = table(cfg, rows, rows[0][1])
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(oe.cli(main))
