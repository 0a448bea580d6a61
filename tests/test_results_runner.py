"""results/run.sh, the runner of every committed curve: it trains from a snapshot of one commit, writes
the curve and its seed file (command, commit), and exits with oe.py's status, so that a queue of seeds
(`results/GROUP/run.sh VARIANT EPOCHS 0 1 2 -- FLAGS`) goes on after a finished run and stops after a failed one."""
import glob
import os
import shutil
import subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = ["--env", "BitFlip", "--n-bits", "4", "--cycles", "2", "--optim-steps", "2",
        "--hidden", "16", "--layers", "1", "--test-episodes", "2", "--demos", "none"]


def project_commit(tmp_path, docs_mb=0):
    """The project's code as one commit of a repository of its own (run.sh snapshots a commit), with
    docs_mb of figures in docs/ (extracted before most of the code, as the real repository's are)."""
    repo = tmp_path / "repo"
    os.makedirs(repo / "results")
    if docs_mb:
        os.makedirs(repo / "docs")
        (repo / "docs" / "figures.bin").write_bytes(os.urandom(docs_mb << 20))
    for f in glob.glob(os.path.join(ROOT, "*.py")):
        shutil.copy(f, repo)
    shutil.copy(os.path.join(ROOT, "results", "run.sh"), repo / "results")
    git = ["git", "-c", "user.name=test", "-c", "user.email=test@example.invalid"]
    for cmd in (["init", "-q"], ["add", "-A"], ["commit", "-qm", "snapshot"]):
        subprocess.run(git + cmd, cwd=repo, check=True, capture_output=True)
    return repo


def queue_commit(repo):
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=repo, text=True,
                          capture_output=True, check=True).stdout.strip()


def queue(repo, tmp_path, seeds, extra, epochs):
    """A queue of seeds, as the results folders' run.sh scripts start them: one run.sh call per seed."""
    env = {**os.environ, "OE_RUNS": str(tmp_path / "runs"), "OE_COPY_EVERY": "1", "OE_COMMIT": queue_commit(repo)}
    flags = " ".join(TINY + ["--epochs", str(epochs), *extra])
    loop = 'for s in "$@"; do results/run.sh group variant "$s" ' + flags + "; done"
    return dict(args=["bash", "-euc", loop, "queue", *map(str, seeds)], cwd=repo, env=env, text=True)


def run_seeds(repo, tmp_path, *seeds, extra=(), epochs=1):
    return subprocess.run(**queue(repo, tmp_path, seeds, extra, epochs), capture_output=True, timeout=300)


def run_seeds_in_background(repo, tmp_path, *seeds, extra=(), epochs=1):
    return subprocess.Popen(**queue(repo, tmp_path, seeds, extra, epochs),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def test_a_queue_of_seeds_runs_every_seed_and_writes_each_curve_with_its_command(tmp_path):
    repo = project_commit(tmp_path)
    done = run_seeds(repo, tmp_path, 0, 1)
    assert done.returncode == 0, done.stderr
    out = repo / "results" / "group" / "variant"
    for seed in (0, 1):
        assert (out / f"seed{seed}.csv").read_text().count("\n") == 2      # the header and one epoch
        info = (out / f"seed{seed}.txt").read_text()
        assert f"--seed {seed}" in info and "IN FLIGHT" not in info


def test_runs_started_at_once_from_a_new_commit_share_its_snapshot(tmp_path):
    """Two queues started together (one per core) both find the commit's snapshot whole: the first to
    need it writes it aside and renames it into place, so the other never runs from a half-written one."""
    repo = project_commit(tmp_path, docs_mb=64)
    queues = [run_seeds_in_background(repo, tmp_path, seed) for seed in (0, 1)]
    for queue in queues:
        out, err = queue.communicate(timeout=300)
        assert queue.returncode == 0, err
    snapshots = glob.glob(f"/tmp/oe-snapshot-{queue_commit(repo)}*")
    assert len(snapshots) == 1                                             # no half-written copy left
    shutil.rmtree(snapshots[0])                                            # its 64 MB of figures


def test_a_failed_run_stops_the_queue_with_its_exit_status(tmp_path):
    repo = project_commit(tmp_path)
    failed = run_seeds(repo, tmp_path, 0, 1, extra=["--n-demos", "-3"])
    assert failed.returncode == 2 and "error:" in failed.stderr
    assert failed.stderr.count("error:") == 1                              # seed 1 never started


def test_a_run_already_trained_that_far_is_left_alone_with_its_seed_file(tmp_path):
    repo = project_commit(tmp_path)
    assert run_seeds(repo, tmp_path, 0).returncode == 0
    out = repo / "results" / "group" / "variant"
    before = {f: (out / f).read_bytes() for f in ("seed0.csv", "seed0.txt")}
    again = run_seeds(repo, tmp_path, 0)                                   # as a resumed queue does
    assert again.returncode == 0 and "nothing to do" in again.stdout
    assert {f: (out / f).read_bytes() for f in before} == before           # start and wall time kept


def test_a_resumed_run_keeps_its_first_start_and_lists_each_resume(tmp_path):
    repo = project_commit(tmp_path)
    assert run_seeds(repo, tmp_path, 0).returncode == 0
    info = repo / "results" / "group" / "variant" / "seed0.txt"
    started = [line for line in info.read_text().splitlines() if line.startswith("started: ")]
    for epochs in (2, 3):                                                  # extended twice
        assert run_seeds(repo, tmp_path, 0, epochs=epochs).returncode == 0
    lines = info.read_text().splitlines()
    assert [line for line in lines if line.startswith("started: ")] == started
    assert sum(line.startswith("resumed: ") for line in lines) == 2
    assert (repo / "results" / "group" / "variant" / "seed0.csv").read_text().count("\n") == 4


def test_a_run_whose_checkpoint_was_lost_in_flight_trains_again_and_says_so(tmp_path):
    repo = project_commit(tmp_path)
    assert run_seeds(repo, tmp_path, 0).returncode == 0
    out = repo / "results" / "group" / "variant"
    info = out / "seed0.txt"
    # as a session that ended mid-run leaves it: the seed file IN FLIGHT, then the machine and its runs gone
    in_flight = [line if not line.startswith("wall:") else "wall:    IN FLIGHT since then, 60 s so far"
                 for line in info.read_text().splitlines()]
    info.write_text("\n".join(in_flight) + "\n")
    steps = (out / "seed0.csv").read_text().splitlines()[-1].split(",")[1]
    shutil.rmtree(tmp_path / "runs")
    assert run_seeds(repo, tmp_path, 0, epochs=2).returncode == 0
    lines = info.read_text().splitlines()
    lost = [line for line in lines if line.startswith("lost: ")]
    assert len(lost) == 1 and f"lost its checkpoint at {steps} env steps" in lost[0]
    assert not any("IN FLIGHT" in line for line in lines)
    assert (out / "seed0.csv").read_text().count("\n") == 3                # trained again from the start
    assert run_seeds(repo, tmp_path, 0, epochs=3).returncode == 0          # a later resume keeps the record
    assert [line for line in info.read_text().splitlines() if line.startswith("lost: ")] == lost


def test_the_play_table_keeps_the_rows_of_runs_whose_checkpoints_are_gone(tmp_path):
    """results/versus_demonstrator.sh rewrites a group's table from the checkpoints it finds; a run played
    in an earlier session whose machine (and checkpoint) is gone keeps its row, as measured then."""
    repo = project_commit(tmp_path)
    shutil.copy(os.path.join(ROOT, "results", "versus_demonstrator.sh"), repo / "results")
    demos = tmp_path / "demos.npz"
    subprocess.run(["python", "demos.py", "--env", "FetchPickAndPlace", "--episodes", "2", "--out", str(demos)],
                   cwd=repo, check=True, capture_output=True)
    table = repo / "results" / "group" / "versus_demonstrator.md"
    os.makedirs(table.parent)
    table.write_text("| policy | success (200 test episodes) | median steps to success |\n|---|---:|---:|\n"
                     "| demonstrator (old.npz) | 0.100 (its 9 episodes) | 9.0 |\n| oe-s0 | 0.015 | 69.0 |\n")
    env = {**os.environ, "OE_RUNS": str(tmp_path / "no-runs")}
    done = subprocess.run(["bash", "results/versus_demonstrator.sh", "group", "FetchPickAndPlace", str(demos)],
                          cwd=repo, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    rows = table.read_text().splitlines()
    assert rows[2].startswith("| demonstrator (demos.npz) | 1.000 (its 2 episodes) |")   # measured again
    assert rows[3:] == ["| oe-s0 | 0.015 | 69.0 |"]                                       # kept as it was
