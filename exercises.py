"""Exercises: write one piece of the algorithm yourself, then check it against oe.py.

    import exercises
    exercises.show("q_filter")                 # the task, the equation, the signature
    def my_mask(q_demo, q_pi): ...
    exercises.check("q_filter", my_mask)       # compares with oe.py on random inputs, says what is wrong

    python exercises.py                        # lists the exercises and their tasks

The reference solutions are oe.py's own functions (`exercises.check(name, exercises.reference(name))`
passes, and CI runs exactly that), so the checks cannot drift from the code they teach. An answer
with the wrong signature or shapes gets a one-line hint with the signature, never a traceback.
"""
from __future__ import annotations

import sys
from dataclasses import dataclass
from typing import Callable

import numpy as np
import torch

import demo_file
import envs
import oe


@dataclass
class Exercise:
    task: str                       # what to write, with the equation
    signature: str
    reference: Callable             # oe.py's implementation, in the exercise's signature
    compare: Callable               # (answer, reference) -> None, or raises AssertionError saying what is wrong


def _close(mine, ref, what: str, hint: str, atol=1e-5):
    mine, ref = np.asarray(mine, np.float64), np.asarray(ref, np.float64)
    if mine.shape != ref.shape:
        raise AssertionError(f"{what}: your answer has shape {mine.shape}, oe.py's has {ref.shape}")
    bad = np.flatnonzero(~np.isclose(mine, ref, atol=atol).reshape(-1))
    if len(bad):
        i = bad[0]
        raise AssertionError(f"{what}: {len(bad)} of {mine.size} values differ; e.g. element {i}: yours "
                             f"{mine.reshape(-1)[i]:.4g}, oe.py's {ref.reshape(-1)[i]:.4g}. {hint}")


# 1. HER `final` -------------------------------------------------------------------------------

def _final_reference(ag, g, relabel):
    """ag (T+1, d) achieved goals of one episode, g (T, d) its goals, relabel (T,) bool."""
    t = np.arange(len(g))[relabel]
    out = g.copy()
    out[relabel] = ag[oe.her_goal_index(t, len(g), "final", np.random.default_rng(0))]
    return out


def _final_compare(mine, ref):
    rng = np.random.default_rng(1)
    for _ in range(50):
        T, d = int(rng.integers(2, 30)), int(rng.integers(1, 5))
        ag, g = rng.normal(size=(T + 1, d)), rng.normal(size=(T, d))
        relabel = rng.random(T) < 0.8
        _close(mine(ag, g.copy(), relabel), ref(ag, g.copy(), relabel), "relabelled goals",
               "Relabelled rows take the episode's LAST achieved goal ag[T] (the state after the last "
               "action); the other rows keep their goal.")


# 2. HER `future` ------------------------------------------------------------------------------

def _future_reference(t, T, rng):
    return oe.her_goal_index(t, T, "future", rng)


def _future_compare(mine, ref):
    T = 10
    t = np.repeat(np.arange(T), 2000)
    idx = np.asarray(mine(t, T, np.random.default_rng(2)))
    if idx.shape != t.shape:
        raise AssertionError(f"indices: shape {idx.shape}, expected {t.shape}")
    if (idx <= t).any():
        raise AssertionError(f"an index t' <= t (first at t = {t[idx <= t][0]}): future goals come from LATER "
                             f"in the episode, t' in [t+1, T]; ag[t+1] is the goal achieved by the step at t")
    if (idx > T).any():
        raise AssertionError("an index t' > T: ag has entries 0..T only")
    for step in range(T):                     # uniform over t+1..T: chi-square against the counts
        counts = np.bincount(idx[t == step] - step - 1, minlength=T - step)
        expected = 2000 / (T - step)
        chi2 = ((counts - expected) ** 2 / expected).sum()
        if chi2 > 3 * (T - step) + 30:
            raise AssertionError(f"at t = {step} the indices are not uniform over [t+1, T] (counts {counts})")


# 3. The critic's target ---------------------------------------------------------------------

def _target_reference(r, q_next, gamma):
    return oe.critic_target(torch.as_tensor(r), torch.as_tensor(q_next), gamma, 1.0 / (1.0 - gamma)).numpy()


def _target_compare(mine, ref):
    rng = np.random.default_rng(3)
    r = -rng.integers(0, 2, 500).astype(np.float32)
    q_next = rng.uniform(-80, 30, 500).astype(np.float32)
    _close(mine(r, q_next, 0.98), ref(r, q_next, 0.98), "targets",
           "y = r + gamma * Q'(s', pi'(s')), clipped to [-1/(1-gamma), 0]: rewards are in {-1, 0}, so no "
           "return can be positive or below -1/(1-gamma).", atol=1e-4)


# 3b. The DQN target (the discrete toy's learner) ------------------------------------------------

def _dqn_target_reference(r, q_next, gamma):
    return oe.dqn_target(torch.as_tensor(r), torch.as_tensor(q_next), gamma, 1.0 / (1.0 - gamma)).numpy()


def _dqn_target_compare(mine, ref):
    rng = np.random.default_rng(7)
    r = -rng.integers(0, 2, 400).astype(np.float32)
    q_next = rng.uniform(-70, 20, (400, 6)).astype(np.float32)
    _close(mine(r, q_next, 0.98), ref(r, q_next, 0.98), "targets",
           "y = r + gamma * max over a' of Q'(s', a') (the best next action, one value per row, q_next.max(-1)), "
           "clipped to [-1/(1-gamma), 0].", atol=1e-4)


# 4. The BC loss ------------------------------------------------------------------------------

def _bc_reference(pi, a, keep):
    return float(oe.bc_loss(torch.as_tensor(pi), torch.as_tensor(a), torch.as_tensor(keep)))


def _bc_compare(mine, ref):
    rng = np.random.default_rng(4)
    for _ in range(50):
        n = int(rng.integers(1, 64))
        pi, a = rng.uniform(-1, 1, (n, 4)).astype(np.float32), rng.uniform(-1, 1, (n, 4)).astype(np.float32)
        keep = rng.random(n) < 0.5
        _close(mine(pi, a, keep), ref(pi, a, keep), "L_BC",
               "L_BC = sum over the KEPT rows of ||pi(s_i) - a_i||^2: a sum, not a mean, over rows and "
               "action dimensions; rows not kept (agent rows, rows the Q-filter rejects) add nothing.", atol=1e-4)


# 5. The Q-filter -------------------------------------------------------------------------------

def _qfilter_reference(q_demo, q_pi):
    return oe.q_filter_mask(torch.as_tensor(q_demo), torch.as_tensor(q_pi)).numpy()


def _qfilter_compare(mine, ref):
    rng = np.random.default_rng(5)
    q_demo, q_pi = rng.normal(size=300), rng.normal(size=300)
    q_pi[:20] = q_demo[:20]
    m, r = np.asarray(mine(q_demo, q_pi)), ref(q_demo, q_pi)
    if m.shape != r.shape:
        raise AssertionError(f"mask: shape {m.shape}, expected one entry per demo row {r.shape}")
    if m.dtype != bool:
        raise AssertionError("mask: return booleans (one per row), not a number")
    if (m[:20] != r[:20]).any():
        raise AssertionError("ties: where Q(s, a_demo) == Q(s, pi(s)) the demo action is not better, keep False")
    if (m != r).any():
        raise AssertionError("mask: keep a demo row exactly where Q(s_i, a_i) > Q(s_i, pi(s_i)), the critic "
                             "judging the demonstrator's action better than the actor's")


# 6. The normaliser ---------------------------------------------------------------------------

def _norm_reference(batches, x, eps, clip):
    n = oe.Normalizer(x.shape[-1], eps, clip)
    for b in batches:
        n.update(b)
    return n(torch.as_tensor(x, dtype=torch.float32)).numpy()


def _norm_compare(mine, ref):
    rng = np.random.default_rng(6)
    batches = [rng.normal(3, 2, size=(int(rng.integers(1, 50)), 3)) for _ in range(10)]
    batches.append(np.full((40, 3), 1.0) * [1, 0, 0])          # a coordinate with tiny variance
    x = rng.normal(3, 20, size=(100, 3))
    _close(mine(batches, x, 0.01, 5.0), ref(batches, x, 0.01, 5.0), "normalised x",
           "(x - mean) / std with the mean and std of EVERY row of every batch so far, std at least eps, "
           "then clipped to [-clip, clip].", atol=1e-3)


# 7. Reset to a demonstration state -----------------------------------------------------------

def _reset_reference(env, demos, rng):
    return oe.reset_to_demo_state(env, demos, rng)


def _reset_compare(mine, ref):
    import demos as demos_module
    gid = "FetchPickAndPlace-v4"
    env = envs.make_env(oe.Config(env="FetchPickAndPlace", demos="none"))
    arrays, meta = demos_module.record(gid, 3, seed=11)
    d = demo_file.Demos(arrays["obs"], arrays["achieved_goal"], arrays["desired_goal"], arrays["actions"],
                        arrays["success"], {k: arrays[k] for k in demo_file.STATE_KEYS}, meta)
    for seed in range(5):
        env.reset(seed=seed)
        mine_obs = mine(env, d, np.random.default_rng(seed))
        mine_goal = env.unwrapped.goal.copy()
        env.reset(seed=seed)
        ref_obs = ref(env, d, np.random.default_rng(seed))
        _close(mine_obs["observation"], ref_obs["observation"], "observation after the reset",
               "Draw the demo with rng.integers(E) and then the step with rng.integers(T), set qpos, qvel and "
               "the mocap pose of that state (demo_file.set_sim_state does it), and return the observation there.")
        _close(mine_goal, env.unwrapped.goal, "the episode's goal",
               "The goal becomes the demonstration's FINAL achieved goal, ag[episode, -1], not its original goal.")


EXERCISES = {
    "final_relabel": Exercise(
        "HER with the `final` strategy: for the rows to relabel, replace the goal by the episode's last achieved "
        "goal ag[T]; keep the others.", "relabel_final(ag: (T+1, d), g: (T, d), relabel: (T,) bool) -> (T, d)",
        _final_reference, _final_compare),
    "future_index": Exercise(
        "HER with the `future` strategy: for transitions at times t, draw t' uniformly from t+1 .. T (ag[t'] "
        "becomes the goal).", "future_index(t: (n,) int, T: int, rng: np.random.Generator) -> (n,) int",
        _future_reference, _future_compare),
    "critic_target": Exercise(
        "The critic's target y = r + gamma Q'(s', pi'(s')), clipped to [-1/(1-gamma), 0].",
        "target(r: (n,), q_next: (n,), gamma: float) -> (n,)", _target_reference, _target_compare),
    "dqn_target": Exercise(
        "DQN's target for discrete actions (the HER paper's bit-flipping): y = r + gamma max_a' Q'(s', a'), "
        "clipped to [-1/(1-gamma), 0]; q_next holds Q' of every action at s'.",
        "target(r: (n,), q_next: (n, |A|), gamma: float) -> (n,)", _dqn_target_reference, _dqn_target_compare),
    "bc_loss": Exercise(
        "The behaviour-cloning loss L_BC = sum_i ||pi(s_i) - a_i||^2 over the kept rows (Section IV-B).",
        "bc(pi: (n, |A|), a: (n, |A|), keep: (n,) bool) -> float", _bc_reference, _bc_compare),
    "q_filter": Exercise(
        "The Q-filter: keep demo row i exactly where Q(s_i, a_i) > Q(s_i, pi(s_i)) (Section IV-C).",
        "mask(q_demo: (n,), q_pi: (n,)) -> (n,) bool", _qfilter_reference, _qfilter_compare),
    "normalizer": Exercise(
        "The input normaliser: running mean and std over all rows seen, std >= eps, output clipped to +-clip.",
        "normalise(batches: list of (m, d), x: (n, d), eps: float, clip: float) -> (n, d)",
        _norm_reference, _norm_compare),
    "demo_reset": Exercise(
        "Reset to a demonstration state (Section IV-D): draw a demo and a step of it, put the simulator in that "
        "state, make the demo's final achieved goal the goal, return the observation.",
        "reset(env, demos: demos.Demos, rng: np.random.Generator) -> observation dict",
        _reset_reference, _reset_compare),
}


def unknown(name: str) -> str:
    return f"no exercise {name!r}; the exercises: {', '.join(EXERCISES)}"


def show(name: str):
    if name not in EXERCISES:
        print(unknown(name))
        return
    ex = EXERCISES[name]
    print(f"{name}: {ex.task}\n  write: {ex.signature}")


def reference(name: str) -> Callable:
    if name not in EXERCISES:
        raise ValueError(unknown(name))
    return EXERCISES[name].reference


def check(name: str, answer: Callable) -> bool:
    """Compare `answer` with oe.py's implementation; print what is wrong (or that it matches)."""
    if name not in EXERCISES:
        print(f"✗ {unknown(name)}")
        return False
    ex = EXERCISES[name]
    try:
        ex.compare(answer, ex.reference)
    except AssertionError as e:
        print(f"✗ {name}: {e}")
        return False
    except Exception as e:      # a wrong signature or shape: the same one-line hint, never a traceback
        print(f"✗ {name}: calling your answer failed ({type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}); "
              f"write: {ex.signature}")
        return False
    print(f"✓ {name}: matches oe.py")
    return True


def main(argv: list[str]) -> int:
    """`python exercises.py`: every exercise with its task; `python exercises.py NAME`: that one."""
    if argv:
        if argv[0] not in EXERCISES:
            print(f"error: {unknown(argv[0])}", file=sys.stderr)
            return 2
        show(argv[0])
        return 0
    for name, ex in EXERCISES.items():
        print(f"{name}: {ex.task}")
    print("\nTo do one: in Python (or notebooks/), `import exercises; exercises.show(NAME)` prints what to write;\n"
          "write the function, then `exercises.check(NAME, your_function)` compares it with oe.py's on random inputs.")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
