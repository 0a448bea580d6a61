"""benchmark.py prints every row it promises (figures themselves are measured, never asserted)."""
import benchmark
import demos


def test_the_benchmark_table_has_every_row_including_the_demo_mechanisms_cost(tmp_path, capsys):
    demo_file = str(tmp_path / "d.npz")
    demos.save(demo_file, *demos.record("FetchPickAndPlace-v4", 3, seed=1))
    out = tmp_path / "table.md"
    assert benchmark.main(["--env", "FetchPickAndPlace", "--demos", demo_file, "--n-demos", "3", "--hidden", "16",
                           "--layers", "1", "--optim-steps", "2", "--seconds", "0.05", "--out", str(out),
                           "--run-dir", str(tmp_path / "run")]) == 0
    table = out.read_text()
    for row in ("(a) physics floor", "(b) env step", "(b) env episodes", "(c) oe.py rollout loop",
                "resets to demo states", "(d) training", "(e) one optimisation step, batch 256",
                "plain eager-PyTorch DDPG update, batch 1024", "(f) step with demo rows", "demo mechanisms add",
                "peak memory"):
        assert row in table, row
    captured = capsys.readouterr()
    assert table in captured.out
    # while it measures, a line per stage (with the time so far) on stderr, and a closing line
    stages = "\n".join(line for line in captured.err.splitlines() if line.strip().startswith("["))
    assert stages.startswith("  [") and "(a) physics floor" in stages.splitlines()[0]
    for row in ("(b) env episodes", "(c) oe.py rollout loop", "(d) training", "(e) one optimisation step, batch 1024",
                "(f) step with demo rows"):
        assert row in stages, row
    assert captured.err.strip().splitlines()[-1].startswith("benchmark: done in")


def test_the_worker_comparison_passes_on_only_oe_flags():
    argv = ["--env", "FetchPush", "--workers", "2", "--scaling-epochs=3", "--seconds", "1", "--epochs", "9",
            "--cycles", "5"]
    assert benchmark.strip_benchmark_flags(argv) == ["--env", "FetchPush", "--cycles", "5"]


def test_the_speed_table_gives_each_precision_beside_the_plain_fp32_update_and_the_worker_rates(tmp_path):
    demo_file = str(tmp_path / "d.npz")
    demos.save(demo_file, *demos.record("FetchPickAndPlace-v4", 3, seed=1))
    table = benchmark.speed_table(seconds=0.05, workers=2, epochs=2, cycles=1, threads=1, env_names=("FetchReach",),
                                  demos=demo_file)
    for row in ("| 256 |", "| 1024 |", "plain fp32 eager", "oe.py bf16 / plain fp32", "| FetchReach | fp32 |",
                "| FetchReach | bf16 |", "2 workers / 1", "native bf16 matmuls"):
        assert row in table, row


def test_the_acting_row_times_the_numpy_layers_beside_the_same_actor_in_torch(capsys):
    assert benchmark.main(["--acting", "--recipe", "pick-and-place", "--seconds", "0.05"]) == 0
    out = capsys.readouterr().out
    assert "| numpy |" in out and "| torch |" in out and "acting per epoch" in out
