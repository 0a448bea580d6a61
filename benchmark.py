"""Where the time goes: physics, env, rollout loop, optimisation step, full training; and peak memory.

    python benchmark.py --env FetchPickAndPlace            # the paper's method (demos, batch 1024)
    python benchmark.py --env FetchPush --demos none       # HER alone (batch 256)
    python benchmark.py --env FetchPush --out results/benchmark.md

Rows, each as steps/s and as a ratio to the physics floor:
  (a) physics floor: raw mujoco.mj_step x the env's substeps (what one env step must cost at least)
  (b) the env through Gymnasium (gym.make, wrappers included), random actions, on the same states;
      then whole episodes of it (resets included), the work that (c) drives
  (c) oe.py's rollout loop without optimisation (batched actor, exploration noise, recording), the
      overhead it adds to (b)'s episodes; and with resets to demo states when demos are on
  (d) full training at the configured ratio of optimisation steps to env steps
  (e) one optimisation step of oe.py at batch 256 and at batch 1024 (with demo rows when demos are
      on), beside a plain eager-PyTorch DDPG update of the same size, the floor
  (f) with demos: a step (sampling included) with the demo mechanisms (mixed batch, Q-filter, BC)
      against the same step without them, and the cost they add
Any flag of oe.py's Config is accepted (e.g. --num-envs, --hidden, --torch-threads).

    python benchmark.py --env FetchPickAndPlace --workers 2   # env steps/s of 2 torchrun workers vs 1
"""
from __future__ import annotations

import dataclasses
import platform
import os
import resource
import subprocess
import sys
import tempfile
import time

import mujoco
import numpy as np
import torch

import cli
import demos as demos_module
import envs
import errors
import hardware
import oe
import recipes
import plot_results


class Rows(list):
    """The benchmark's (label, steps/s) rows. Each is announced on stderr as soon as it is measured, so
    that a person waiting sees every stage go by (the table comes at the end)."""

    def __init__(self, rows=()):
        super().__init__()
        self.t0 = time.time()
        self += rows

    def append(self, row):
        super().append(row)
        announce(self.t0, f"{row[0].strip()}: " + ("n/a" if row[1] is None else f"{row[1]:,.0f}/s"))

    def __iadd__(self, rows):
        for row in rows:
            self.append(row)
        return self


def announce(t0: float, text: str):
    print(f"  [{time.time() - t0:5.0f} s] {text}", file=sys.stderr, flush=True)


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
    demos_module.ensure_cached(cfg)
    run = oe.Run(cfg)
    cfg, dims = run.cfg, run.dims
    env = envs.make_env(cfg)
    steps_per_rollout = len(run.envs) * dims["T"]
    physics, env_rate = physics_and_env_rates(env, seconds)
    rows = Rows([("(a) physics floor (mj_step x substeps)", physics), ("(b) env step through Gymnasium", env_rate)])

    actions = run.rng.uniform(-1, 1, (dims["T"], dims["u"])).astype(np.float32)

    def episodes():
        for e in run.envs:
            e.reset()
        for t in range(dims["T"]):
            for e in run.envs:
                e.step(actions[t])
    episode_rate = rate(episodes, 1, seconds) * steps_per_rollout
    rows.append(("(b) env episodes through Gymnasium (resets included)", episode_rate))

    def one_rollout(reset_prob=0.0):
        ep, _ = oe.rollout(run.envs, run.agent, dims, run.rng, explore=True, demos=run.demos, reset_prob=reset_prob)
        run.buffer.store(ep)
    rollout_rate = rate(one_rollout, 1, seconds) * steps_per_rollout
    rows.append((f"(c) oe.py rollout loop, no optimisation: adds {episode_rate / rollout_rate - 1:.0%} to (b)'s "
                 f"episodes", rollout_rate))
    demo_resets = cfg.reset_prob if (cfg.resets and run.demos is not None) else 0.0
    if demo_resets:
        rows.append((f"(c) the same with resets to demo states (p = {demo_resets})",
                     rate(lambda: one_rollout(demo_resets), 1, seconds) * steps_per_rollout))

    def train_cycle():
        one_rollout(demo_resets)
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
    if run.demo_buf is not None:
        rows += demo_mechanism_cost(run, seconds)
    return rows


def demo_mechanism_cost(run: oe.Run, seconds: float) -> list[tuple[str, float]]:
    """Sampling + update at the run's batch size with the paper's demo mechanisms (N_D demo rows,
    Q-filter, BC loss) and without them (all rows from R, no BC), on equal networks."""
    cfg = run.cfg
    plain_cfg = dataclasses.replace(cfg, bc=False, qfilter=False)
    plain = oe.Agent(plain_cfg, run.dims, envs.min_reward(run.envs[0]), run.agent.ag_in_o)
    plain.load_state_dict(run.agent.state_dict())

    def with_demos():
        run.agent.update(oe.sample_minibatch(cfg, run.buffer, run.demo_buf, run.reward_fn, run.rng))

    def without():
        plain.update(oe.sample_minibatch(plain_cfg, run.buffer, None, run.reward_fn, run.rng))
    # interleaved, best of 3 each, so that a change in machine load hits both alike
    a, b = 0.0, 0.0
    for _ in range(3):
        a, b = max(a, rate(with_demos, 3, seconds / 3)), max(b, rate(without, 3, seconds / 3))
    return [(f"(f) step with demo rows, Q-filter and BC, batch {cfg.batch_size} (sampling included)", a),
            (f"    the same step without them: the demo mechanisms add {b / a - 1:.0%}", b)]


def training_rate(argv: list[str], processes: int, epochs: int) -> float:
    """Env steps per second of a short training run of `processes` torchrun workers (1: plain python),
    from the run's own log: every worker's steps counted, the first epoch (warm-up) left out."""
    flags = argv + ["--epochs", str(epochs), "--no-progress", "--test-episodes", "2"]
    with tempfile.TemporaryDirectory() as tmp:
        launcher = [sys.executable] if processes == 1 else [sys.executable, "-m", "torch.distributed.run",
                                                            "--standalone", f"--nproc_per_node={processes}"]
        here = os.path.dirname(os.path.abspath(__file__))
        r = subprocess.run(launcher + [os.path.join(here, "oe.py"), *flags, "--run-dir", tmp],
                           capture_output=True, text=True)
        if r.returncode:
            raise errors.UsageError(f"the {processes}-process run failed: {r.stderr.strip().splitlines()[-1]}")
        log = plot_results.read(os.path.join(tmp, "progress.csv"))
    return (log["env_steps"][-1] - log["env_steps"][0]) / (log["wall_s"][-1] - log["wall_s"][0])


def worker_scaling(argv: list[str], workers: int, epochs: int) -> str:
    """Env steps per second of `workers` torchrun workers against one process, same flags."""
    lines = ["| processes | env steps/s (all workers) | speed-up |", "|---:|---:|---:|"]
    base, t0 = None, time.time()
    for n in (1, workers):
        value = training_rate(argv, n, epochs)
        announce(t0, f"{n} process(es): {value:,.0f} env steps/s")
        base = base or value
        lines.append(f"| {n} | {value:,.0f} | {value / base:.2f} |")
    return "\n".join(lines)


PRECISIONS = ("fp32", "bf16")
SPEED_ENVS = ("FetchPickAndPlace", "FetchStack2")


def speed_table(seconds: float, workers: int, epochs: int, cycles: int, threads: int, env_names=SPEED_ENVS,
                demos: str = "auto") -> str:
    """The speed issue's figures side by side, one machine, one run of this script:
    (e) the paper's optimisation step (demo rows, Q-filter, BC) in each precision at batch 256 and
        1024, beside a plain eager DDPG update of the same size in fp32 (and in bf16 autocast);
    (d) training env steps/s of the paper's method on FetchPickAndPlace and FetchStack2, in each
        precision, one process and `workers` torchrun workers."""
    lines = ["(e) one optimisation step, FetchPickAndPlace's sizes, 3x256, 1 torch thread", "",
             "| batch | plain fp32 eager | plain bf16 autocast | oe.py fp32 | oe.py bf16 | oe.py bf16 / plain fp32 |",
             "|---:|---:|---:|---:|---:|---:|"]
    t0 = time.time()
    n_demos = 100 if demos == "auto" else len(np.load(demos)["success"])
    cfg = oe.Config(env="FetchPickAndPlace", demos=demos, n_demos=n_demos, run_dir="/tmp/oe-benchmark",
                    progress=False, torch_threads=threads)
    demos_module.ensure_cached(cfg)
    run = oe.Run(cfg)
    for _ in range(4):
        ep, _ = oe.rollout(run.envs, run.agent, run.dims, run.rng, explore=True)
        run.buffer.store(ep)
    n_in, n_act = run.dims["o"] + run.dims["g"], run.dims["u"]
    for batch_size in (256, 1024):
        ms = {}
        for precision in PRECISIONS:
            cfg = dataclasses.replace(run.cfg, batch_size=batch_size, precision=precision)
            agent = oe.Agent(cfg, run.dims, envs.min_reward(run.envs[0]), run.agent.ag_in_o)
            agent.load_state_dict(run.agent.state_dict())
            batch = oe.sample_minibatch(cfg, run.buffer, run.demo_buf, run.reward_fn, run.rng)
            ms[f"oe {precision}"] = 1000 / rate(lambda a=agent, b=batch: a.update(b), 5, seconds)
            plain = plain_ddpg_update(n_in, n_act, cfg.hidden, cfg.layers, batch_size)

            def plain_step(p=plain, bf16=precision == "bf16"):
                with torch.autocast("cpu", dtype=torch.bfloat16, enabled=bf16):
                    p()
            ms[f"plain {precision}"] = 1000 / rate(plain_step, 5, seconds)
        lines.append(f"| {batch_size} | {ms['plain fp32']:.1f} ms | {ms['plain bf16']:.1f} ms | {ms['oe fp32']:.1f} ms "
                     f"| {ms['oe bf16']:.1f} ms | {ms['plain fp32'] / ms['oe bf16']:.2f}x |")
        announce(t0, f"(e) batch {batch_size}: " + ", ".join(f"{k} {v:.1f} ms" for k, v in ms.items()))
    lines += ["", f"(d) training env steps/s, the paper's method, {cycles} cycles per epoch, {epochs} epochs (the "
              f"first left out), 1 torch thread per process", "",
              f"| env | precision | 1 process | {workers} workers | {workers} workers / 1 |", "|---|---|---:|---:|---:|"]
    for env in env_names:
        for precision in PRECISIONS:
            flags = ["--env", env, "--precision", precision, "--cycles", str(cycles), "--torch-threads", str(threads)]
            one = training_rate(flags, 1, epochs)
            announce(t0, f"(d) {env} {precision}, 1 process: {one:,.0f} env steps/s")
            many = training_rate(flags, workers, epochs)
            announce(t0, f"(d) {env} {precision}, {workers} workers: {many:,.0f} env steps/s")
            lines.append(f"| {env} | {precision} | {one:,.0f} | {many:,.0f} | {many / one:.2f}x |")
    machine = (f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, native bf16 matmuls: "
               f"{hardware.native_bf16_matmuls()}, python {platform.python_version()}, torch {torch.__version__}, "
               f"mujoco {mujoco.__version__}")
    return "\n".join([machine, ""] + lines)


def strip_benchmark_flags(argv: list[str]) -> list[str]:
    """The oe.py flags among benchmark.py's: drops its own and --epochs (the scaling runs set their own)."""
    own, kept, skip = {"--workers", "--scaling-epochs", "--seconds", "--out", "--epochs"}, [], False
    for a in argv:
        if skip:
            skip = False
        elif a.split("=")[0] in own:
            skip = "=" not in a
        else:
            kept.append(a)
    return kept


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
    t0 = time.time()
    for name in names:
        env = envs.make_env(oe.Config(env=name, demos="none"))
        phys, step = max((physics_and_env_rates(env, seconds) for _ in range(3)), key=lambda r: r[1] / r[0])
        announce(t0, f"{envs.env_id(name)}: physics {phys:,.0f}/s, env {step:,.0f}/s")
        lines.append(f"| {envs.env_id(name)} | {phys:,.0f} | {step:,.0f} | {step / phys:.2f} |")
    return "\n".join(lines)


def table(cfg: oe.Config, rows, floor) -> str:
    lines = [f"{envs.env_id(cfg.env)}, method {cli.method_name(cfg)}, {cfg.num_envs} envs, torch threads "
             f"{cfg.torch_threads}; {platform.processor() or platform.machine()}, {platform.node()}, "
             f"python {platform.python_version()}, torch {torch.__version__}, mujoco {mujoco.__version__}",
             "", "| measure | per second | ratio to (a) |", "|---|---:|---:|"]
    for name, value in rows:
        ratio = f"{value / floor:.2f}" if (floor and value and name[1] in "bcd") else ""
        lines.append(f"| {name} | {value:,.0f} | {ratio} |" if value else f"| {name} | n/a | |")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    lines += ["", f"peak memory (max RSS): {peak:.0f} MiB"]
    return "\n".join(lines)


def acting_paths(cfg, seconds: float) -> str:
    """Agent.act's numpy layers against the same actor in torch, per call for cfg.num_envs envs, and acting's
    share of one training epoch at cfg's settings (its epoch's env steps over its measured steps/s)."""
    run = oe.Run(dataclasses.replace(cfg, demos="none"))
    agent, rng = run.agent, np.random.default_rng(0)
    o = rng.standard_normal((cfg.num_envs, run.dims["o"])).astype(np.float32)
    g = rng.standard_normal((cfg.num_envs, run.dims["g"])).astype(np.float32)

    @torch.no_grad()
    def torch_act():
        return torch.tanh(oe.mlp_forward(agent.actor.net, agent.inputs(o, g))).numpy()
    per_call = {name: rate(f, 100, seconds) for name, f in (("numpy", lambda: agent.act(o, g, False, rng)),
                                                       ("torch", torch_act))}
    calls_per_epoch = cfg.cycles * run.dims["T"] + cfg.test_episodes * run.dims["T"] / cfg.num_envs
    lines = [f"acting, {envs.env_id(cfg.env)}, {cfg.num_envs} envs a call, 1 torch thread", "",
             "| path | calls/s | us a call | acting per epoch |", "|---|---:|---:|---:|"]
    lines += [f"| {name} | {r:,.0f} | {1e6 / r:.0f} | {calls_per_epoch / r:.1f} s |" for name, r in per_call.items()]
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = recipes.expand(list(sys.argv[1:] if argv is None else argv))[1]
    p = cli.build_parser()
    p.description = __doc__.split("\n")[0]
    p.add_argument("--seconds", type=float, default=3.0, help="time per measurement")
    p.add_argument("--out", help="also write the table to this file")
    p.add_argument("--env-rates", action="store_true", help="only the step rates of FetchPickAndPlace and "
                   "FetchStack with 1, 2, 3 and 6 blocks beside their physics")
    p.add_argument("--workers", type=int, help="instead, compare the env steps/s of this many torchrun "
                   "workers with one process (short training runs with the other flags given)")
    p.add_argument("--scaling-epochs", type=int, default=4, help="epochs of each --workers run")
    p.add_argument("--speed", action="store_true", help="instead, the precision table: one optimisation step "
                   "per precision beside the plain fp32 update, and training env steps/s of FetchPickAndPlace "
                   "and FetchStack2 in each precision, 1 process and 2 workers")
    p.add_argument("--acting", action="store_true", help="instead, Agent.act's numpy layers against the same "
                   "actor in torch, per call and per epoch at the other flags' settings (e.g. --recipe stack2)")
    args = p.parse_args(argv)
    t0 = time.time()
    if args.acting:
        given = {f.name: getattr(args, f.name) for f in dataclasses.fields(oe.Config) if hasattr(args, f.name)}
        text = acting_paths(cli.config_from_args({**given, "run_dir": "/tmp/oe-benchmark"}), args.seconds)
    elif args.speed:
        text = speed_table(args.seconds, 2, args.scaling_epochs, getattr(args, "cycles", 10),
                           getattr(args, "torch_threads", 1))
    elif args.workers:
        if args.workers < 2 or args.scaling_epochs < 3:
            raise errors.UsageError("--workers must be at least 2 and --scaling-epochs at least 3")
        passed = list(argv if argv is not None else sys.argv[1:])
        text = worker_scaling(strip_benchmark_flags(passed), args.workers, args.scaling_epochs)
    elif args.env_rates:
        text = env_rates(["FetchPickAndPlace", "FetchStack1", "FetchStack2", "FetchStack3", "FetchStack6"],
                         args.seconds)
    else:
        given = {f.name: getattr(args, f.name) for f in dataclasses.fields(oe.Config) if hasattr(args, f.name)}
        given.setdefault("run_dir", "/tmp/oe-benchmark")
        cfg = cli.config_from_args(given)
        rows = measure(cfg, args.seconds)
        text = table(cfg, rows, rows[0][1])
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text + "\n")
    print(f"benchmark: done in {time.time() - t0:.0f} s" + (f", table written to {args.out}" if args.out else ""),
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(cli.cli(main))
