"""What a trained run's critic makes of its data, and what its Q-filter keeps (Sections IV-B, IV-C).

    python diagnose.py runs/stack2/oe-s0                  # a run dir (or its checkpoint.pt)
    python diagnose.py runs/stack2/oe-s0 --bins 10 --batches 20

reads the run's checkpoint (networks, replay buffer R, and its demonstrations R_D) and prints four
markdown tables:

1. The critic's squared Bellman error (Q(s, a) - y)^2 on minibatches drawn exactly as training draws
   them, separately on the agent's rows (from R) and the demo rows (from R_D), by reward, and the
   share of it carried by the worst 1% of rows: a large share says a few transitions the critic
   cannot fit, not a target wrong everywhere.
2. Along the demonstrations, in bins of their time steps and with each demo's own goal: the fraction
   of demo actions the Q-filter keeps (Q(s, a_D) > Q(s, pi(s))), the mean margin Q(s, a_D) - Q(s, pi(s)),
   and the mean BC error ||pi(s) - a_D||^2. It shows in which phase of the task the filter drops the
   demonstrator's actions, and by how much the critic prefers the policy's own. Beside them, whether
   the filter's verdict is only the critic's local slope: the share of rows where the sign of the
   margin is that of its first-order term -grad_a Q(s, a_D) . (pi(s) - a_D), and the cosine between
   grad_a Q and pi(s) - a_D. A share near 1 with a cosine near 0 says the filter decides by the slope
   of Q along the actor's small fitting error, whose direction is unrelated to the critic's: a coin flip.
   Table 2b splits the demos by whether they reach their goal, and the failed ones' rows into those before
   and after they give up (demos.py --success-rate): the margin and what the paper's filter and the run's
   own (its --qfilter-margin) keep on each, i.e. whether the filter drops an imperfect demonstrator's bad
   actions more than its good ones (claim 3).
3. The actor's two gradients on training minibatches, as the update computes them: the norm of
   lambda1 * grad(-J + action L2) (the RL term) and of lambda2 * grad L_BC (the Q-filter applied), and
   the cosine between them: how much the critic's gradient moves the actor next to cloning, and
   whether it pulls the same way.
4. The critic's ranking of whole episodes, each on its own goal: V(s_t) = Q(s_t, pi(s_t)) on the
   demonstrations and on the agent's latest episodes (split by whether they end with the goal met;
   with resets some of them start from demonstration states),
   beside the return the episode then collected, and the AUC of V at the same time step: how often a
   state of a successful agent episode, or of a demonstration, is valued above one of a failing agent
   episode. An AUC near 0.5 says the critic cannot tell the states that lead to success from those
   that do not, whatever its Bellman error.

Runs without demonstrations get table 1 on the agent's rows only; BC alone (no critic) is refused.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys

import numpy as np
import torch

import cli
import demos
import envs
import errors
import oe
import runlog

WORST_FRACTION = 0.01        # the "worst 1% of rows" of table 1
LATEST_EPISODES = 500        # the agent episodes of table 4: the latest, the policy's own
DIAGNOSIS_SEED = 0           # the minibatches of table 1 are the same on every call


def restore(path: str) -> oe.Run:
    """The run as it was when its checkpoint was written: networks, buffer, demonstrations."""
    ckpt = cli.checkpoint_for(path, {})
    if cli.is_policy(ckpt):
        raise errors.UsageError(f"{path} is a policy file: it holds no critic or replay buffer to diagnose")
    cfg = oe.Config(**ckpt["config"])
    if cfg.bc_only:
        raise errors.UsageError(f"{path} is a BC-alone run: it has no critic to diagnose")
    demos.ensure_cached(cfg)
    run = oe.Run(cfg)
    runlog.load_run_state(run, ckpt)
    return run


def bellman_errors(run: oe.Run, n_batches: int, rng: np.random.Generator) -> dict:
    """Per row of n_batches training minibatches: squared Bellman error and reward, agent and demo rows apart."""
    agent, rows = run.agent, {"agent rows (R)": [], "demo rows (R_D)": []}
    for _ in range(n_batches):
        b = oe.sample_minibatch(run.cfg, run.buffer, run.demo_buf, run.reward_fn, rng)
        x, x2 = agent.inputs(b["o"], b["g"]), agent.inputs(b["o2"], b["g"])
        with torch.no_grad():
            q = agent.critic(x, torch.from_numpy(b["u"]))
        err = (q - agent.bellman_target(x2, torch.from_numpy(b["r"]))).square().numpy()
        for name, rows_of in zip(rows, (~b["is_demo"], b["is_demo"])):
            rows[name].append(np.stack([err[rows_of], b["r"][rows_of]], 1))
    return {name: np.concatenate(parts) for name, parts in rows.items() if sum(map(len, parts))}


def bellman_table(errors: dict) -> str:
    lines = ["| rows | n | mean (Q - y)^2 | at r = 0 (goal met) | at r < 0 | share of the worst 1% |",
             "|---|---:|---:|---:|---:|---:|"]
    for name, er in errors.items():
        e, r = er[:, 0], er[:, 1]
        worst = np.sort(e)[-max(1, int(len(e) * WORST_FRACTION)):]
        # r < 0 rather than r = -1: the step reward of FetchStack is minus the blocks not yet placed
        by_r = [f"{e[m].mean():.4f}" if np.any(m) else "" for m in (r == 0, r < 0)]
        lines.append(f"| {name} | {len(e)} | {e.mean():.4f} | {by_r[0]} | {by_r[1]} | {worst.sum() / e.sum():.2f} |")
    return "\n".join(lines)


def demo_rows(run: oe.Run, goals: np.ndarray | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Every demo step as the networks see it, each with its demo's own goal (or goals, (E*T, |g|), in its
    place): inputs (E*T, o+g), a_D (E*T, |A|)."""
    demos, agent = run.demos, run.agent
    E, T = demos.u.shape[:2]
    x = agent.inputs(demos.o[:, :T].reshape(E * T, -1), demos.g.reshape(E * T, -1) if goals is None else goals)
    return x, torch.from_numpy(np.asarray(demos.u, np.float32).reshape(E * T, -1))


def qfilter_along_demos(run: oe.Run, n_bins: int) -> list[dict]:
    """Per bin of demo time steps: Q-filter acceptance, margin Q(s,a_D) - Q(s,pi(s)) and BC error."""
    agent = run.agent
    E, T = run.demos.u.shape[:2]
    x, a = demo_rows(run)
    a.requires_grad_(True)
    q_demo = agent.critic(x, a)
    slope, = torch.autograd.grad(q_demo.sum(), a)          # grad_a Q(s, a) at a = a_D, per row
    with torch.no_grad():
        pi = agent.actor(x)
        q_pi, q_demo, a = agent.critic(x, pi), q_demo.detach(), a.detach()
        margin = q_demo - q_pi
        first_order = -(slope * (pi - a)).sum(-1)          # the margin to first order in pi - a_D
        by_slope = (first_order.sign() == margin.sign()).numpy().reshape(E, T)
        cosine = torch.nn.functional.cosine_similarity(slope, pi - a, dim=-1).numpy().reshape(E, T)
    keep = oe.q_filter_mask(q_demo, q_pi).numpy().reshape(E, T)
    margin = margin.numpy().reshape(E, T)
    bc_err = (pi - a).square().sum(-1).numpy().reshape(E, T)
    edges = np.linspace(0, T, n_bins + 1).round().astype(int)
    return [{"steps": (int(lo), int(hi) - 1), "kept": keep[:, lo:hi].mean(), "margin": margin[:, lo:hi].mean(),
             "bc_error": bc_err[:, lo:hi].mean(), "by_slope": by_slope[:, lo:hi].mean(),
             "cosine": cosine[:, lo:hi].mean()} for lo, hi in zip(edges[:-1], edges[1:]) if hi > lo]


def qfilter_table(bins: list[dict]) -> str:
    lines = ["| demo steps | Q-filter keeps | mean Q(s,a_D) - Q(s,pi(s)) | mean \\|\\|pi(s) - a_D\\|\\|^2 "
             "| verdict = sign of the slope term | cos(grad_a Q, pi(s) - a_D) |", "|---|---:|---:|---:|---:|---:|"]
    lines += [f"| {b['steps'][0]}-{b['steps'][1]} | {b['kept']:.2f} | {b['margin']:+.3f} | {b['bc_error']:.4f} "
              f"| {b['by_slope']:.2f} | {b['cosine']:+.2f} |" for b in bins]
    return "\n".join(lines)


def give_up_rows(actions: np.ndarray, success: np.ndarray) -> np.ndarray:
    """(episodes, T) mask of the rows where a demo that fails has given up: the trailing run of
    demos.GIVE_UP actions (standing still, gripper open) that ends it, as demos.ImperfectDemonstrator does."""
    still = np.all(actions == demos.GIVE_UP, axis=-1)
    trailing = np.flip(np.cumprod(np.flip(still, axis=1), axis=1), axis=1).astype(bool)
    return trailing & ~success[:, None]


SUCCEEDED, BEFORE_GIVING_UP, GAVE_UP = ("reach their goal", "do not: rows before they give up",
                                       "do not: their give-up rows (still, gripper open)")


def outcome_masks(demos) -> dict:
    """Table 2b's groups of demo rows, each an (episodes, T) mask: the demos that reach their goal, the rows
    of those that do not before they give up, and their give-up rows."""
    shape = demos.u.shape[:2]
    success = np.broadcast_to(demos.success[:, None].astype(bool), shape)
    gave_up = give_up_rows(demos.u, demos.success)
    return {SUCCEEDED: success, BEFORE_GIVING_UP: ~success & ~gave_up, GAVE_UP: gave_up}


def qfilter_by_outcome(run: oe.Run, sigma_demo: float) -> dict:
    """Table 2b: the margin and what the filters keep on the demos that reach their goal, on the rows of
    those that do not before they give up, and on their give-up rows (the bad actions claim 3's filter
    exists to drop). The run's own filter is its margin k times sigma_D (the RMS Bellman error on the demo
    rows, which Agent.q_filter takes per minibatch and this pools over table 1's), all rows with --no-qfilter."""
    x, a = demo_rows(run)
    with torch.no_grad():
        pi = run.agent.actor(x)
        q_demo, q_pi = run.agent.critic(x, a), run.agent.critic(x, pi)
    shape, cfg = run.demos.u.shape[:2], run.cfg
    margin = (q_demo - q_pi).numpy().reshape(shape)
    bc_err = (pi - a).square().sum(-1).numpy().reshape(shape)
    paper = oe.q_filter_mask(q_demo, q_pi).numpy().reshape(shape)
    own = oe.q_filter_mask(q_demo, q_pi, cfg.qfilter_margin * sigma_demo).numpy().reshape(shape) \
        if cfg.qfilter else np.ones(shape, dtype=bool)
    return {name: {"episodes": int(m.any(axis=1).sum()), "rows": int(m.sum()), "margin": margin[m].mean(),
                   "bc_error": bc_err[m].mean(), "paper": paper[m].mean(), "own": own[m].mean()}
            for name, m in outcome_masks(run.demos).items() if m.any()}


def outcome_table(groups: dict, run: oe.Run, sigma_demo: float) -> str:
    cfg = run.cfg
    own = (f"k sigma_D = {cfg.qfilter_margin} x {sigma_demo:.3f}" if cfg.qfilter_margin else "the paper's") \
        if cfg.qfilter else "none: --no-qfilter"
    lines = [f"| demos that | episodes | rows | mean Q(s,a_D) - Q(s,pi(s)) | mean \\|\\|pi(s) - a_D\\|\\|^2 "
             f"| the paper's filter keeps | this run's filter keeps (margin {own}) |", "|---|---:|---:|---:|---:|---:|---:|"]
    lines += [f"| {name} | {g['episodes']} | {g['rows']} | {g['margin']:+.3f} | {g['bc_error']:.4f} | {g['paper']:.2f} "
              f"| {g['own']:.2f} |" for name, g in groups.items()]
    return "\n".join(lines)


def actor_gradients(run: oe.Run, n_batches: int, rng: np.random.Generator) -> dict:
    """Per minibatch: ||lambda1 grad(-J + L2)||, ||lambda2 grad L_BC|| over the actor's parameters, and
    their cosine; the Q-filter (and --qfilter-margin) as Agent.update applies it, on the pre-step critic."""
    agent, cfg = run.agent, run.cfg
    rl_only = dataclasses.replace(cfg, bc=False)
    params = list(agent.actor.parameters())
    out = {"rl": [], "bc": [], "cos": []}
    for _ in range(n_batches):
        b = oe.sample_minibatch(cfg, run.buffer, run.demo_buf, run.reward_fn, rng)
        x, x2 = agent.inputs(b["o"], b["g"]), agent.inputs(b["o2"], b["g"])
        a, r, d = torch.from_numpy(b["u"]), torch.from_numpy(b["r"]), torch.from_numpy(b["is_demo"])
        with agent.autocast():
            pi = agent.actor(x)
            q_pi = agent.critic(x, pi)
            with torch.no_grad():
                q_demo = agent.critic(x[d], a[d])       # no step here: the pre-step critic's Q(s, a_D) too
        keep = agent.q_filter(q_demo, q_pi[d].detach(), q_demo, agent.bellman_target(x2[d], r[d]))
        l_rl = oe.actor_loss(q_pi, pi, 0.0, rl_only)            # the update's actor loss, its BC term off
        l_bc = cfg.lambda2 * oe.bc_loss(pi[d], a[d], keep)
        g_rl = torch.cat([g.flatten() for g in torch.autograd.grad(l_rl, params, retain_graph=True)])
        g_bc = torch.cat([g.flatten() for g in torch.autograd.grad(l_bc, params)])
        out["rl"].append(g_rl.norm().item())
        out["bc"].append(g_bc.norm().item())
        out["cos"].append(torch.nn.functional.cosine_similarity(g_rl, g_bc, dim=0).item())
    return {k: np.array(v) for k, v in out.items()}


def gradient_table(g: dict) -> str:
    return "\n".join(["| actor gradient | mean | min | max |", "|---|---:|---:|---:|"] + [
        f"| {label} | {g[k].mean():.3g} | {g[k].min():.3g} | {g[k].max():.3g} |" for k, label in
        (("rl", "norm of lambda1 grad(-J + L2), the RL term"), ("bc", "norm of lambda2 grad L_BC"),
         ("cos", "cosine between them"))] + [f"\nRL / BC norm ratio: {g['rl'].mean() / max(g['bc'].mean(), 1e-12):.3g}"])


def episode_values(run: oe.Run, data: dict, episodes: np.ndarray) -> dict:
    """For the given episodes of a buffer's data, on their own goals: V(s_t) = Q(s_t, pi(s_t)), the
    return collected from t to the episode's end (sum of gamma^k r_{t+k}) and whether the goal is met at
    its end."""
    agent, T = run.agent, data["u"].shape[1]
    o, g = data["o"][episodes, :T], data["g"][episodes]
    r = np.asarray(run.reward_fn(data["ag"][episodes, 1:], g), np.float64).reshape(len(episodes), T)
    x = agent.inputs(o.reshape(-1, o.shape[-1]), g.reshape(-1, g.shape[-1]))
    with torch.no_grad(), agent.autocast():
        v = agent.critic(x, agent.actor(x)).float().numpy().reshape(len(episodes), T)
    to_go = r.copy()
    for t in reversed(range(T - 1)):
        to_go[:, t] += run.cfg.gamma * to_go[:, t + 1]
    return {"v": v, "to_go": to_go, "success": r[:, -1] == 0}


def auc_by_step(higher: np.ndarray, lower: np.ndarray) -> float:
    """P(V of a row of `higher` > V of a row of `lower`) at the same time step (columns), averaged
    over the steps: the Mann-Whitney statistic from the ranks of the pooled values."""
    n_hi, n_lo = len(higher), len(lower)
    if not n_hi or not n_lo:
        return float("nan")
    ranks = np.concatenate([higher, lower]).argsort(0, kind="stable").argsort(0) + 1   # per step, from 1
    return float(((ranks[:n_hi].sum(0) - n_hi * (n_hi + 1) / 2) / (n_hi * n_lo)).mean())


def critic_ranking(run: oe.Run) -> dict:
    """Table 4's groups: the demonstrations, and the latest agent episodes by outcome."""
    buf = run.buffer
    latest = (buf.next - 1 - np.arange(min(LATEST_EPISODES, buf.size))) % buf.max_episodes
    agent = episode_values(run, buf.data, latest)
    groups = {"agent episodes, goal met at the end": {k: v[agent["success"]] for k, v in agent.items()},
              "agent episodes, goal not met": {k: v[~agent["success"]] for k, v in agent.items()}}
    if run.demo_buf is not None:
        groups = {"demonstrations": episode_values(run, run.demo_buf.data, np.arange(run.demo_buf.size)), **groups}
    return groups


def ranking_table(groups: dict) -> str:
    T = next(iter(groups.values()))["v"].shape[1]
    half = T // 2
    lines = [f"| episodes | n | V(s_t), t < {half} | V(s_t), t >= {half} | return collected from t, mean |",
             "|---|---:|---:|---:|---:|"]
    for name, g in groups.items():
        cells = [f"{g['v'][:, :half].mean():.2f}", f"{g['v'][:, half:].mean():.2f}", f"{g['to_go'].mean():.2f}"] \
            if len(g["v"]) else ["", "", ""]
        lines.append(f"| {name} | {len(g['v'])} | " + " | ".join(cells) + " |")
    fail = groups["agent episodes, goal not met"]["v"]
    lines.append(f"\nAUC of V at the same step against the failing agent episodes: successful agent episodes "
                 f"{auc_by_step(groups['agent episodes, goal met at the end']['v'], fail):.2f}"
                 + (f", demonstrations {auc_by_step(groups['demonstrations']['v'], fail):.2f}"
                    if "demonstrations" in groups else ""))
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("run", help="a run dir of oe.py, or its checkpoint.pt")
    p.add_argument("--batches", type=int, default=20, help="training minibatches for table 1")
    p.add_argument("--bins", type=int, default=10, help="bins of demo time steps for table 2")
    args = p.parse_args(argv)
    if args.batches < 1 or args.bins < 1:
        raise errors.UsageError("--batches and --bins must be at least 1")
    run = restore(args.run)
    print(f"{args.run}: {cli.method_name(run.cfg)} on {envs.env_id(run.cfg.env)}, epoch {run.epoch}, "
          f"{run.env_steps} env steps\n")
    bellman = bellman_errors(run, args.batches, np.random.default_rng(DIAGNOSIS_SEED))
    print(bellman_table(bellman))
    if run.demos is not None:
        print()
        print(qfilter_table(qfilter_along_demos(run, min(args.bins, run.demos.u.shape[1]))))
        sigma_demo = float(np.sqrt(bellman["demo rows (R_D)"][:, 0].mean()))
        print()
        print(outcome_table(qfilter_by_outcome(run, sigma_demo), run, sigma_demo))
        if run.cfg.bc:
            print()
            print(gradient_table(actor_gradients(run, args.batches, np.random.default_rng(DIAGNOSIS_SEED))))
    print()
    print(ranking_table(critic_ranking(run)))
    return 0


if __name__ == "__main__":
    sys.exit(cli.cli(main))
