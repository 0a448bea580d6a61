"""The results tables: when a curve first holds a target, and the speed-up claim's ratio."""
import numpy as np

import plot_results


def run(successes, steps_per_epoch=1000):
    s = np.asarray(successes, float)
    return {"env_steps": steps_per_epoch * np.arange(1, len(s) + 1), "test_success": s,
            "wall_s": 10.0 * np.arange(1, len(s) + 1)}


def test_a_target_is_reached_when_the_mean_of_5_consecutive_evaluations_first_gets_there():
    r = run([0, 0, 1, 1, 1, 1, 1, 0.5, 1])        # single 1.0s early; first 5-mean >= 0.9 ends at epoch 7
    steps, wall, lowest_after = plot_results.time_to_target(r, 0.9)
    assert (steps, wall, lowest_after) == (7000, 70.0, 0.5)
    assert plot_results.time_to_target(run([0.5] * 10), 0.9) is None


def test_seeds_that_never_reach_the_target_make_the_median_a_lower_bound():
    fast = {"0": run([1] * 10), "1": run([0] * 2 + [1] * 8), "2": run([0] * 4 + [1] * 6)}
    slow = {"0": run([0] * 20), "1": run([0] * 20), "2": run([0] * 14 + [1] * 6)}
    assert plot_results.steps_to(fast, 0.5) == (5000.0, False)     # 5000, 5000, 7000
    assert plot_results.steps_to(slow, 0.5) == (20000.0, True)
    table = plot_results.speedup({"oe": fast, "her": slow}, "oe", "her", targets=(0.5,))
    assert table.splitlines()[-1] == "| 0.5 | 5,000 | > 20,000 | > 4x |"


def write_rising_run(variant_dir):
    """One seed of a variant whose test success rises 0.1 per evaluation of 1,000 env steps."""
    variant_dir.mkdir(parents=True)
    with open(variant_dir / "seed0.csv", "w") as f:
        f.write("env_steps,test_success,wall_s\n" + "".join(f"{1000 * i},{i / 10},{i}\n" for i in range(1, 11)))


def test_also_adds_another_folders_variant_to_the_plot_and_table(tmp_path):
    for folder, variant in (("a", "fast"), ("b", "slow")):
        write_rising_run(tmp_path / folder / variant)
    assert plot_results.main([str(tmp_path / "a"), "--also", str(tmp_path / "b" / "slow")]) == 0
    table = (tmp_path / "a" / "summary.md").read_text()
    assert "| fast | 0 |" in table and "| slow (b) | 0 |" in table
    assert (tmp_path / "a" / "success.png").exists()
    assert plot_results.main([str(tmp_path / "a"), "--also", str(tmp_path / "b" / "none")]) == 2


def test_a_reference_level_is_drawn_and_a_malformed_one_refused(tmp_path):
    write_rising_run(tmp_path / "g" / "v")
    assert plot_results.main([str(tmp_path / "g"), "--reference", "demonstrator=0.37"]) == 0
    assert (tmp_path / "g" / "success.png").exists()
    fig = plot_results.plot(plot_results.load(str(tmp_path / "g")), str(tmp_path / "p.png"), "t", {"demonstrator": 0.37})
    dashed = [line for line in fig.axes[0].lines if line.get_label() == "demonstrator"]
    assert len(dashed) == 1 and list(dashed[0].get_ydata()) == [0.37, 0.37]
    assert plot_results.main([str(tmp_path / "g"), "--reference", "demonstrator"]) == 2
    assert plot_results.main([str(tmp_path / "g"), "--reference", "demonstrator=high"]) == 2


def test_the_target_level_of_the_table_can_be_chosen_and_must_be_a_success_rate(tmp_path):
    write_rising_run(tmp_path / "g" / "v")        # its 5-eval mean: 0.7 at 9,000 steps, 0.8 at 10,000
    assert plot_results.main([str(tmp_path / "g"), "--target", "0.75"]) == 0
    table = (tmp_path / "g" / "summary.md").read_text()
    assert "env steps to 0.75" in table and "| v | 0 | 10,000 |" in table
    assert plot_results.main([str(tmp_path / "g")]) == 0
    assert "| v | 0 | not reached |" in (tmp_path / "g" / "summary.md").read_text()
    assert plot_results.main([str(tmp_path / "g"), "--target", "80"]) == 2


def test_a_bootstrap_interval_contains_the_centre_of_a_symmetric_case_and_shrinks_with_more_seeds():
    rng = np.random.default_rng(0)
    widths = []
    for seeds in (5, 20, 80):
        w = []
        for _ in range(5):                 # averaged over draws: one small sample can be unusually tight
            x = 0.5 + 0.1 * rng.standard_normal(seeds)
            point, lo, hi = plot_results.bootstrap_ci([x], reps=1000)
            assert lo <= np.median(x) <= hi and lo <= point <= hi
            w.append(hi - lo)
        widths.append(np.mean(w))
    assert widths[0] > widths[1] > widths[2]


def test_the_difference_of_two_variants_has_an_interval_above_zero_only_when_one_clearly_beats_the_other():
    clear = plot_results.bootstrap_ci([[0.8, 0.82, 0.85, 0.79], [0.2, 0.25, 0.22, 0.18]], reps=2000)
    assert clear[1] > 0
    same = plot_results.bootstrap_ci([[0.5, 0.6, 0.4], [0.55, 0.45, 0.5]], reps=2000)
    assert same[1] < 0 < same[2]
    assert plot_results.iqm([0, 1, 1, 1, 1, 1, 1, 10]) == 1.0      # the outer quarters are trimmed


def test_target_policy_curves_are_drawn_and_tabled_as_variants_of_their_own(tmp_path):
    v = tmp_path / "g" / "method"
    v.mkdir(parents=True)
    with open(v / "seed0.csv", "w") as f:       # run with --test-target-policy: both curves
        f.write("env_steps,test_success,test_success_target,wall_s\n" +
                "".join(f"{1000 * i},{i / 20},{i / 10},{i}\n" for i in range(1, 11)))
    with open(v / "seed1.csv", "w") as f:       # run without it: an empty target column
        f.write("env_steps,test_success,test_success_target,wall_s\n" +
                "".join(f"{1000 * i},{i / 20},,{i}\n" for i in range(1, 11)))
    assert plot_results.main([str(tmp_path / "g"), "--target-policy", "--target", "0.5"]) == 0
    table = (tmp_path / "g" / "summary.md").read_text()
    assert "| method | 0 | not reached |" in table and "| method | 1 | not reached |" in table
    assert "| method, target policy | 0 | 7,000 |" in table          # seed 1 has no target-policy curve:
    assert "| method, target policy | 1 | 0.80 (no interval from 1 seed) |" in table  # one seed: no interval


def test_a_window_mean_averages_the_evaluations_ending_at_a_mark_and_only_once_the_run_is_there():
    rows = [{"env_steps": str(1000 * (i + 1)), "test_success": str(v), "test_success_target": "nan"}
            for i, v in enumerate([0.0, 0.2, 0.4, 0.6, 0.8, 1.0])]
    assert plot_results.window_mean(rows, "test_success", 6000) == np.mean([0.2, 0.4, 0.6, 0.8, 1.0])
    assert plot_results.window_mean(rows, "test_success", 5000) == np.mean([0.0, 0.2, 0.4, 0.6, 0.8])
    assert plot_results.window_mean(rows, "test_success", 4000) is None          # fewer than 5 evaluations
    assert plot_results.window_mean(rows, "test_success", 7000) is None          # not there yet
    assert plot_results.window_mean(rows, "test_success_target", 6000) is None   # not logged


def test_the_best_window_is_the_highest_5_evaluation_mean_and_where_it_ends():
    rows = [{"env_steps": str(1000 * (i + 1)), "test_success": str(v), "test_success_target": "nan"}
            for i, v in enumerate([0.0, 0.2, 0.4, 0.6, 0.8, 1.0, 0.0])]
    assert plot_results.best_window(rows, "test_success") == "0.60 (6k)"          # 0.2 ... 1.0, ending at 6k
    assert plot_results.best_window(rows, "test_success_target") == "-"           # not logged
    assert plot_results.best_window(rows[:4], "test_success") == "-"              # fewer than 5 evaluations


def test_smoothing_averages_each_seeds_last_evaluations_and_must_be_at_least_one(tmp_path):
    assert np.allclose(plot_results.smoothed([0, 1, 1, 0, 1], 2), [0, 0.5, 1, 0.5, 0.5])
    assert np.allclose(plot_results.smoothed([0.2, 0.4], 1), [0.2, 0.4])
    for variant in ("keep-a", "keep-b", "drop"):
        write_rising_run(tmp_path / variant)
    assert plot_results.main([str(tmp_path), "--only", "keep-a", "keep-b", "--smooth", "5"]) == 0
    table = (tmp_path / "summary.md").read_text()
    assert "keep-a" in table and "keep-b" in table and "drop" not in table
    assert plot_results.main([str(tmp_path), "--only", "keep", "--leave-out", "keep-b"]) == 0
    table = (tmp_path / "summary.md").read_text()
    assert "keep-a" in table and "keep-b" not in table and "drop" not in table
    assert plot_results.main([str(tmp_path), "--smooth", "0"]) == 2


def test_steps_cuts_every_curve_at_one_budget_and_must_leave_each_run_an_evaluation(tmp_path):
    write_rising_run(tmp_path / "g" / "v")        # 0.1 per 1,000 steps: its last 5 to 6,000 steps average 0.4
    assert plot_results.main([str(tmp_path / "g"), "--steps", "6000"]) == 0
    table = (tmp_path / "g" / "summary.md").read_text()
    assert "| 0.40 | 6,000 |" in table
    assert plot_results.main([str(tmp_path / "g"), "--steps", "500"]) == 2
    assert plot_results.main([str(tmp_path / "g"), "--steps", "0"]) == 2


def test_an_estimate_from_one_seed_on_a_side_is_written_without_an_interval():
    assert plot_results.estimate([[0.8, 0.6], [0.2]], "+") == "+0.50 (no interval from 1 seed)"
    assert plot_results.estimate([[0.4]]) == "0.40 (no interval from 1 seed)"
    assert plot_results.estimate([[0.8, 0.6], [0.2, 0.2]], "+") == "+0.50 [+0.40, +0.60]"


def test_finished_leaves_out_the_seeds_whose_seed_file_says_they_were_still_training(tmp_path):
    for variant in ("done", "training"):
        write_rising_run(tmp_path / "g" / variant)
    (tmp_path / "g" / "done" / "seed0.txt").write_text("wall:    3600 s (this invocation)\n")
    (tmp_path / "g" / "training" / "seed0.txt").write_text("wall:    IN FLIGHT since then, 60 s so far\n")
    assert plot_results.main([str(tmp_path / "g"), "--finished"]) == 0
    table = (tmp_path / "g" / "summary.md").read_text()
    assert "| done | 0 |" in table and "training" not in table
    assert plot_results.main([str(tmp_path / "g")]) == 0                   # without it every curve counts
    assert "| training | 0 |" in (tmp_path / "g" / "summary.md").read_text()
