"""Every exercise's check passes oe.py's own answer and catches a typical wrong one, saying why."""
import numpy as np
import pytest

import exercises
import demo_file


@pytest.mark.parametrize("name", sorted(exercises.EXERCISES))
def test_the_reference_answer_passes_its_check(name):
    assert exercises.check(name, exercises.reference(name))


WRONG = {
    "final_relabel": (lambda ag, g, relabel: np.where(relabel[:, None], ag[-2], g), "LAST achieved goal"),
    "future_index": (lambda t, T, rng: t + rng.integers(0, T - t + 0 * t), "LATER"),
    "critic_target": (lambda r, q, gamma: r + gamma * q, "clipped"),
    "dqn_target": (lambda r, q, gamma: np.clip(r + gamma * q.mean(-1), -50, 0), "max over a'"),
    "bc_loss": (lambda pi, a, keep: float((((pi - a) ** 2).sum(1) * keep).mean()), "a sum, not a mean"),
    "q_filter": (lambda qd, qp: qd >= qp, "ties"),
    "normalizer": (lambda batches, x, eps, clip: (x - np.concatenate(batches).mean(0)) /
                   np.concatenate(batches).std(0), "clipped"),
    "demo_reset": (None, "FINAL achieved goal"),
}


def wrong_demo_reset(env, demos, rng):
    d, i = int(rng.integers(len(demos.u))), int(rng.integers(demos.u.shape[1]))
    return demo_file.set_sim_state(env, demos.state_at(d, i), goal=demos.g[d, 0])   # the original goal


@pytest.mark.parametrize("name", sorted(WRONG))
def test_a_wrong_answer_fails_its_check_with_a_hint(name, capsys):
    answer, hint = WRONG[name]
    assert not exercises.check(name, answer or wrong_demo_reset)
    assert hint in capsys.readouterr().out


def test_there_are_at_least_five_exercises_and_each_says_what_to_write(capsys):
    assert len(exercises.EXERCISES) >= 5
    for name in exercises.EXERCISES:
        exercises.show(name)
        assert "write:" in capsys.readouterr().out


@pytest.mark.parametrize("name", sorted(exercises.EXERCISES))
def test_an_answer_with_the_wrong_signature_gets_a_one_line_hint_not_a_traceback(name, capsys):
    assert not exercises.check(name, lambda r, q, g, c, extra: None)
    out = capsys.readouterr().out
    assert out.startswith(f"✗ {name}: calling your answer failed (TypeError") and "write:" in out
    assert out.count("\n") == 1


def test_python_exercises_py_lists_every_exercise_with_its_task_and_how_to_check_one():
    import subprocess
    import sys
    out = subprocess.run([sys.executable, exercises.__file__], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0
    for name, ex in exercises.EXERCISES.items():
        assert f"{name}: {ex.task}" in out.stdout
    assert "exercises.check(NAME" in out.stdout


def test_an_unknown_exercise_is_one_line_naming_the_known_ones(capsys):
    exercises.show("qfilter")
    assert exercises.check("qfilter", lambda qd, qp: qd > qp) is False
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 2 and all("no exercise 'qfilter'; the exercises: " in li and "q_filter" in li for li in lines)
