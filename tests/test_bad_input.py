"""Bad input, tried as a careless user and as an attacker would: every case ends in one line starting
`error:`, exit status 2 (1 for a run that cannot go on), no traceback, bounded memory, and nothing in a
run directory created or changed."""
import contextlib
import io
import json
import os
import subprocess
import sys
import tracemalloc
import zipfile

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

import cli
import demo_file
import demos
import envs
import errors
import runlog
import oe
from npz_edits import rewrite

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PICK = "FetchPickAndPlace-v4"


@pytest.fixture(scope="module")
def pick_env():
    return envs.make_env(oe.Config(env="FetchPickAndPlace", demos="none"))


@pytest.fixture(scope="module")
def pick_file(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("demos") / "pick.npz")
    demos.save(path, *demos.record(PICK, 3, seed=11))
    return path


def one_error_line(stderr: str) -> str:
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and not stderr.startswith("Traceback"), stderr
    return lines[0]


def cli_error(capsys, main, args) -> str:
    assert cli.cli(main, args) == 2
    return one_error_line(capsys.readouterr().err)


# -- 2. memory: a small file that declares many episodes ------------------------------------------

def compressed_zeros_npz(path, shapes: dict, meta: dict):
    """An .npz of zeros of the given shapes, written a chunk at a time: megabytes on disk, gigabytes
    once unpacked."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        for key, (shape, dtype) in shapes.items():
            with archive.open(key + ".npy", "w", force_zip64=True) as fp:
                np.lib.format.write_array_header_1_0(fp, {"descr": np.dtype(dtype).str, "fortran_order": False,
                                                          "shape": shape})
                left = int(np.prod(shape)) * np.dtype(dtype).itemsize
                chunk = bytes(1 << 22)
                while left > 0:
                    fp.write(chunk[:min(left, len(chunk))])
                    left -= len(chunk)
        with archive.open("meta.npy", "w") as fp:
            np.lib.format.write_array(fp, np.array(json.dumps(meta)))


def pick_shapes(episodes, env):
    dims, states = envs.env_dims(env), demo_file.sim_state_shapes(env)
    T = dims["T"]
    shapes = {"obs": ((episodes, T + 1, dims["o"]), np.float32), "achieved_goal": ((episodes, T + 1, dims["g"]), np.float32),
              "desired_goal": ((episodes, T, dims["g"]), np.float32), "actions": ((episodes, T, dims["u"]), np.float32),
              "success": ((episodes,), np.bool_)}
    shapes.update({k: ((episodes, T + 1) + s, np.float64) for k, s in states.items()})
    return shapes


def test_a_file_declaring_many_episodes_is_read_only_as_far_as_the_episodes_used(tmp_path, pick_env):
    path = str(tmp_path / "zeros.npz")
    shapes = pick_shapes(20_000, pick_env)
    compressed_zeros_npz(path, shapes, {"env_id": PICK})
    unpacked = sum(int(np.prod(s)) * np.dtype(t).itemsize for s, t in shapes.values())
    assert os.path.getsize(path) < unpacked / 500                 # megabytes that unpack to gigabytes
    tracemalloc.start()
    d = demo_file.load(path, PICK, envs.env_dims(pick_env), episodes=2, state_shapes=demo_file.sim_state_shapes(pick_env))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert len(d.u) == 2 and d.states["qpos"].shape[0] == 2
    assert peak < unpacked / 1000                                  # two episodes' worth, not 20,000


def test_describing_a_file_of_many_episodes_holds_one_chunk_of_them_at_a_time(tmp_path, pick_env, capsys):
    path = str(tmp_path / "zeros.npz")
    shapes = pick_shapes(10 * demo_file.CHUNK_EPISODES, pick_env)
    compressed_zeros_npz(path, shapes, {"env_id": PICK})
    unpacked = sum(int(np.prod(s)) * np.dtype(t).itemsize for s, t in shapes.values())
    tracemalloc.start()
    assert demos.main(["--env", "FetchPickAndPlace", "--describe", path]) == 0
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert f"success 0.000 over {10 * demo_file.CHUNK_EPISODES} episodes" in capsys.readouterr().out
    assert peak < unpacked / 3          # a chunk, its checks' temporaries and the figures: not the ten chunks


def test_a_number_array_of_another_item_type_is_refused_from_its_header_before_it_is_read(tmp_path, pick_env):
    path = str(tmp_path / "void.npz")
    shapes = {**pick_shapes(2, pick_env)}
    shapes["obs"] = (shapes["obs"][0], np.dtype(("V", 100_000)))      # 2 x 51 x 25 items of 100 kB: 255 MB unpacked
    compressed_zeros_npz(path, shapes, {"env_id": PICK})
    tracemalloc.start()
    with pytest.raises(demo_file.DemoFileError, match="obs holds .V100000 values, not numbers"):
        demo_file.load(path, PICK, envs.env_dims(pick_env))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 10 << 20


def test_a_baselines_file_whose_pickles_unpack_beyond_the_bound_is_refused_unread(tmp_path, pick_env, monkeypatch):
    path = str(tmp_path / "baselines.npz")
    obs = np.empty((1, 2), object)
    obs[0] = [{"observation": np.zeros(25), "achieved_goal": np.zeros(3), "desired_goal": np.zeros(3)}] * 2
    info = np.empty((1, 1), object)
    info[0, 0] = {"is_success": 0.0}
    np.savez_compressed(path, obs=obs, acs=np.zeros((1, 1, 4)), info=info)
    monkeypatch.setattr(demo_file, "MAX_PICKLED_BYTES", 1024)
    with pytest.raises(demo_file.DemoFileError, match="holds pickled objects that unpack to .* refused unread"):
        demo_file.load(path, PICK, envs.env_dims(pick_env))


def test_asking_for_more_demos_than_a_file_holds_is_refused_before_reading(tmp_path, pick_env):
    path = str(tmp_path / "few.npz")
    compressed_zeros_npz(path, pick_shapes(3, pick_env), {"env_id": PICK})
    with pytest.raises(demo_file.DemoFileError, match="--n-demos 5, but .* holds only 3"):
        demo_file.load(path, PICK, envs.env_dims(pick_env), episodes=5)


def test_a_huge_meta_entry_is_refused_unread(tmp_path, pick_file, pick_env):
    bad = rewrite(pick_file, tmp_path / "meta.npz", meta=np.array("x" * (demo_file.MAX_META_BYTES + 1)))
    with pytest.raises(demo_file.DemoFileError, match="meta entry"):
        demo_file.load(bad, PICK, envs.env_dims(pick_env), episodes=1)


# -- 3. simulator states must fit the env --------------------------------------------------------

@pytest.mark.parametrize("change, words", [
    ({"qpos": lambda q: q[..., :-2]}, "qpos has shape"),
    ({"qvel": lambda q: q[..., :1]}, "qvel has shape"),                 # width 1 would broadcast silently
    ({"mocap_pos": lambda m: m[..., :2]}, "mocap_pos has shape"),
    ({"qpos": lambda q: np.full_like(q, 1e300)}, "beyond any state of the scene"),
])
def test_simulator_states_that_do_not_fit_the_env_are_refused_before_training(
        tmp_path, pick_file, pick_env, change, words, monkeypatch):
    monkeypatch.chdir(tmp_path)                              # MuJoCo would write MUJOCO_LOG.TXT here
    bad = rewrite(pick_file, tmp_path / "bad.npz", **change)
    cfg = oe.Config(env="FetchPickAndPlace", demos=bad, n_demos=3)
    with pytest.raises(errors.UsageError, match=words):
        oe.demos_for_run(cfg, envs.env_dims(pick_env), state_shapes=demo_file.sim_state_shapes(pick_env))
    assert not os.path.exists(tmp_path / "MUJOCO_LOG.TXT")


# -- 7. text from a file cannot make an error span lines ------------------------------------------

def test_a_demo_files_env_id_with_newlines_stays_on_one_escaped_line(tmp_path, pick_file, capsys):
    fake = "FetchReach-v4\nTraceback (most recent call last):\n  File \"x\", line 1"
    bad = rewrite(pick_file, tmp_path / "bad.npz", meta=np.array(json.dumps({"env_id": fake})))
    line = cli_error(capsys, cli.main, ["--env", "FetchPickAndPlace", "--demos", bad, "--n-demos", "3",
                                        "--run-dir", str(tmp_path / "run")])
    assert "made on 'FetchReach-v4\\nTraceback" in line
    assert not os.path.exists(tmp_path / "run")


def test_any_error_text_is_printed_on_one_line(capsys):
    def main(argv):
        raise errors.UsageError("first\nsecond\r\x1b[2Jthird")
    assert one_error_line(cli_error(capsys, main, [])) == "error: first\\nsecond\\r\\x1b[2Jthird"


# -- 8. Minari dataset names ----------------------------------------------------------------------

@pytest.mark.parametrize("name", ["../escape-v0", "TMP/absolute-v0", "bad name!-v0", "oe/../../x-v0", "noversion"])
def test_malformed_minari_names_are_refused_and_create_no_folder(tmp_path, pick_file, name, capsys, monkeypatch):
    name = name.replace("TMP", str(tmp_path))               # an absolute path, inside this test's folder
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "datasets" / "minari"))
    line = cli_error(capsys, demos.main, ["--env", "FetchPickAndPlace", "--from", pick_file, "--to-minari", name])
    assert "not a Minari dataset id" in line
    assert not list(tmp_path.rglob("data"))                  # no dataset folder, inside or outside the root
    line = cli_error(capsys, cli.main, ["--env", "FetchPickAndPlace", "--demos", "minari:" + name,
                                        "--run-dir", str(tmp_path / "run")])
    assert "not a Minari dataset id" in line


def test_the_cli_reports_video_and_demo_errors_of_a_subprocess_in_one_line(tmp_path):
    out = subprocess.run([sys.executable, os.path.join(ROOT, "demos.py"), "--env", "FetchPickAndPlace",
                          "--episodes", "1", "--to-minari", "../escape-v0"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=300, env={**os.environ, "MINARI_DATASETS_PATH": str(tmp_path / "m")})
    assert out.returncode == 2
    one_error_line(out.stderr)


# -- 4. every numeric flag has its range ----------------------------------------------------------

TINY = ["--env", "BitFlip", "--n-bits", "4", "--cycles", "1", "--optim-steps", "2", "--hidden", "8", "--layers", "1",
        "--test-episodes", "2", "--epochs", "1", "--no-progress"]
NUMERIC = [f for f in oe.dataclasses.fields(oe.Config) if f.type in ("int", "float", "int | None", "float | None")]
INTEGER = {f.name for f in NUMERIC if f.type.startswith("int")}


def test_every_numeric_config_field_has_exactly_one_range():
    groups = (cli.AT_LEAST_1, cli.AT_LEAST_0, cli.ABOVE_0, cli.IN_0_1, cli.IN_0_1_OPEN)
    for f in NUMERIC:
        assert sum(f.name in g for g in groups) == 1, f.name


def out_of_range(name: str):
    """Values outside the field's range, NaN and infinities (for ints: the nearest integers outside)."""
    if name in cli.AT_LEAST_1:
        return [0, -5]
    if name in cli.AT_LEAST_0:
        return [-1] if name in INTEGER else [-1e-3, -1, float("nan"), float("inf")]
    if name in cli.ABOVE_0:
        return [0.0, -1.0, float("nan"), float("inf")]
    return [-0.1, 2.0, float("nan")] + ([1.0] if name in cli.IN_0_1_OPEN else [])


@settings(max_examples=60, deadline=None)
@given(st.sampled_from([(f.name, v) for f in NUMERIC for v in out_of_range(f.name)]),
       st.sampled_from(["train", "play", "resume"]))
def test_an_out_of_range_value_in_any_mode_is_one_error_line_and_touches_nothing(tmp_path_factory, case, mode):
    name, value = case
    flag = "--" + name.replace("_", "-")
    text = str(int(value)) if isinstance(value, int) else repr(value)
    d = tmp_path_factory.mktemp("fuzz")
    run_dir = d / "run"
    args = {"train": TINY + ["--run-dir", str(run_dir)], "play": ["--play", str(run_dir)],
            "resume": ["--resume", str(run_dir)]}[mode] + [flag, text]
    err = in_process_error(args)
    assert err.startswith("error: ") and flag in err, err
    assert not run_dir.exists()


def in_process_error(args) -> str:
    """cli_error without pytest's capsys, which a hypothesis test cannot take."""
    buf = io.StringIO()
    with contextlib.redirect_stderr(buf), contextlib.redirect_stdout(io.StringIO()):
        assert cli.cli(cli.main, args) == 2
    return one_error_line(buf.getvalue())


def test_batch_size_0_is_refused_rather_than_becoming_the_default(capsys, tmp_path):
    line = cli_error(capsys, cli.main, TINY + ["--batch-size", "0", "--run-dir", str(tmp_path / "r")])
    assert "--batch-size must be at least 1" in line


def test_playing_zero_test_episodes_is_refused(capsys, tmp_path):
    assert cli.cli(cli.main, TINY + ["--run-dir", str(tmp_path / "r")]) == 0
    capsys.readouterr()
    assert "--test-episodes must be at least 1" in cli_error(capsys, cli.main, ["--play", str(tmp_path / "r"),
                                                                                 "--test-episodes", "0"])


# -- 5. file-system errors -------------------------------------------------------------------------

def test_a_run_dir_that_is_a_file_or_cannot_be_made_is_one_line(capsys, tmp_path):
    (tmp_path / "afile").write_text("mine")
    assert "is a file" in cli_error(capsys, cli.main, TINY + ["--run-dir", str(tmp_path / "afile")])
    assert (tmp_path / "afile").read_text() == "mine"
    assert "cannot write the run directory" in cli_error(capsys, cli.main, TINY + ["--run-dir", "/proc/oe-run"])


def test_unwritable_video_and_demo_paths_are_refused_before_any_work(capsys, tmp_path):
    assert cli.cli(cli.main, ["--env", "FetchReach", *TINY[4:], "--run-dir", str(tmp_path / "r")]) == 0
    capsys.readouterr()
    assert "cannot write the video" in cli_error(capsys, cli.main, ["--play", str(tmp_path / "r"),
                                                                    "--video", "/proc/x.gif"])
    assert "cannot write the demo file" in cli_error(capsys, demos.main, ["--env", "FetchPickAndPlace", "--episodes",
                                                                          "1", "--out", "/proc/x.npz"])
    assert "cannot write the video" in cli_error(capsys, demos.main, ["--env", "FetchPickAndPlace", "--episodes", "1",
                                                                      "--video", "/proc/x.gif"])


def disk_full(*args, **kwargs):
    raise OSError(28, "No space left on device")


@pytest.mark.parametrize("target", ["config.json", "progress.csv", "success.png", "events"])
def test_a_full_disk_while_writing_any_log_is_one_line_and_leaves_no_half_file(capsys, tmp_path, monkeypatch, target):
    import builtins
    real_open = builtins.open

    def full_disk_open(file, mode="r", *a, **kw):
        if "w" in mode and os.path.basename(str(file)).startswith(os.path.splitext(target)[0] + ".tmp"):
            disk_full()
        return real_open(file, mode, *a, **kw)
    if target == "events":
        import torch.utils.tensorboard as tb
        monkeypatch.setattr(tb.SummaryWriter, "add_scalar", disk_full)
    elif target == "success.png":
        import plot_results
        monkeypatch.setattr(plot_results, "plot", disk_full)
    else:
        monkeypatch.setattr(builtins, "open", full_disk_open)
    d = tmp_path / "run"
    code = cli.cli(cli.main, TINY + ["--run-dir", str(d)])
    line = one_error_line(capsys.readouterr().err)
    assert "No space left on device" in line
    if target == "config.json":
        assert code == 2 and not (d / "config.json").exists()
    else:
        assert code == 1 and "epoch 1" in line
    assert not [f for f in os.listdir(d) if ".tmp" in f]


# -- 6. checkpoints that load but are malformed ----------------------------------------------------

@pytest.fixture(scope="module")
def good_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("good") / "run"
    assert cli.cli(cli.main, TINY + ["--run-dir", str(d)]) == 0
    return d


@pytest.mark.parametrize("damage, words", [
    (lambda c: {"format": 1}, "lacks config"),
    (lambda c: {k: v for k, v in c.items() if k != "agent"}, "lacks agent"),
    (lambda c: {**c, "config": {**c["config"], "surprise": 1}}, "does not know: 'surprise'"),
    (lambda c: {**c, "config": {**c["config"], "hidden": 0}}, "--hidden must be at least 1"),
    (lambda c: {**c, "dims": {"o": 1}}, "dims"),
    (lambda c: {**c, "agent": {**c["agent"], "actor": {}}}, "does not fit"),
])
@pytest.mark.parametrize("mode", ["--play", "--resume"])
def test_a_malformed_checkpoint_is_one_line_on_play_and_resume(good_run, tmp_path, capsys, damage, words, mode):
    import shutil
    import torch
    d = tmp_path / "copy"
    shutil.copytree(good_run, d)
    ckpt = runlog.load_checkpoint(str(d))
    torch.save(damage(ckpt), d / runlog.CHECKPOINT)
    before = {f: (d / f).read_bytes() for f in os.listdir(d) if (d / f).is_file()}
    line = cli_error(capsys, cli.main, [mode, str(d)] + (["--epochs", "2"] if mode == "--resume" else []))
    assert words in line, line
    assert {f: (d / f).read_bytes() for f in os.listdir(d) if (d / f).is_file()} == before


# -- 9. smaller: nothing overwritten, consistent files, true messages ------------------------------

def test_a_run_dir_with_an_earlier_runs_logs_but_no_checkpoint_is_not_overwritten(capsys, tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    (d / "progress.csv").write_text("epoch\n1\n")
    line = cli_error(capsys, cli.main, TINY + ["--run-dir", str(d)])
    assert "earlier run but no checkpoint" in line and (d / "progress.csv").read_text() == "epoch\n1\n"


def test_a_divergence_in_the_first_epoch_says_no_checkpoint_was_written(capsys, tmp_path, monkeypatch):
    real_update = oe.DQNAgent.update
    monkeypatch.setattr(oe.DQNAgent, "update", lambda self, b, **kw: {**real_update(self, b, **kw),
                                                                      "critic_loss": float("nan")})
    assert cli.cli(cli.main, TINY + ["--run-dir", str(tmp_path / "run")]) == 1
    line = one_error_line(capsys.readouterr().err)
    assert "epoch 1: critic_loss is nan" in line and "no checkpoint was written" in line


def test_a_failed_checkpoint_write_names_the_epoch_and_leaves_the_logs_at_the_checkpoint(capsys, tmp_path, monkeypatch):
    import torch
    d = tmp_path / "run"
    assert cli.cli(cli.main, TINY + ["--run-dir", str(d)]) == 0
    monkeypatch.setattr(torch, "save", disk_full)
    assert cli.cli(cli.main, ["--resume", str(d), "--epochs", "2"]) == 1
    line = one_error_line(capsys.readouterr().err)
    assert line.startswith("error: epoch 2: cannot write checkpoint") and "that of epoch 1" in line
    assert len((d / "progress.csv").read_text().splitlines()) == 1 + 1      # header and epoch 1: no epoch ahead


# -- integers too large to hold, argparse's own errors, flags that need another ------------------------

def test_every_integer_setting_has_an_upper_bound_a_machine_can_hold():
    import dataclasses
    ints = {f.name for f in dataclasses.fields(oe.Config) if f.type in ("int", "int | None")}
    assert ints == set(cli.AT_MOST)


@pytest.mark.parametrize("args, says", [
    (["--hidden", str(10**18)], "--hidden must be at most 4,096"),
    (["--layers", str(10**18)], "--layers must be at most"),
    (["--n-bits", str(10**18), "--env", "BitFlip"], "--n-bits must be at most"),
    (["--buffer-size", str(10**18)], "--buffer-size must be at most"),
    (["--batch-size", "1000000000"], "--batch-size must be at most"),
    (["--num-envs", str(10**18)], "--num-envs must be at most"),
    (["--torch-threads", str(10**18)], "--torch-threads must be at most"),
    (["--seed", str(2**64)], "--seed must be at most"),
    (["--play", "nowhere", "--seed", str(2**64)], "--seed must be at most"),
    (["--epochs", "nan"], "argument --epochs: invalid int value: 'nan'"),
    (["--gamma", "-inf"], "--gamma must be a finite number, got -inf"),
    (["--no-such-flag"], "unrecognized arguments: --no-such-flag"),
    (["--video-episodes", "2"], "--video-episodes sets how many episodes --video renders"),
    (["--play", "nowhere", "--video", "x.gif", "--video-episodes", "101"], "--video-episodes must be in [1, 100]"),
])
def test_a_value_no_machine_holds_or_argparse_refuses_is_one_line_exit_2_and_no_run_folder(args, says, tmp_path):
    out = subprocess.run([sys.executable, os.path.join(ROOT, "oe.py"), *args, "--run-dir", str(tmp_path / "run")],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2 and says in one_error_line(out.stderr), out.stderr
    assert not os.path.exists(tmp_path / "run")


@pytest.mark.parametrize("args, says", [
    (["--seed", "-1", "--out", "x.npz"], "--seed must be in [0, 4,294,967,295], got -1"),
    (["--slowdown", "nan", "--out", "x.npz"], "--slowdown must be a finite number"),
    (["--noise", "inf", "--out", "x.npz"], "--noise must be a finite number"),
    (["--perturb", "nan", "--out", "x.npz"], "--perturb must be a finite number"),
    (["--detour", "inf", "--out", "x.npz"], "--detour must be a finite number"),
    (["--episodes", "0", "--video", "x.gif"], "--episodes must be in [1, 100,000]"),
    (["--episodes", "nan"], "argument --episodes: invalid int value"),
])
def test_every_demos_py_flag_is_range_checked_in_one_line_in_every_mode(args, says, tmp_path):
    out = subprocess.run([sys.executable, os.path.join(ROOT, "demos.py"), *args], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2 and says in one_error_line(out.stderr), out.stderr
    assert os.listdir(tmp_path) == []


def test_a_demonstrator_that_almost_never_succeeds_is_stopped_in_one_line_not_left_looping(capsys, monkeypatch,
                                                                                         tmp_path):
    monkeypatch.setattr(demos, "MAX_ATTEMPTS_PER_EPISODE", 2)
    monkeypatch.chdir(tmp_path)
    message = cli_error(capsys, demos.main, ["--env", "FetchPickAndPlace", "--episodes", "1", "--slowdown", "50",
                                             "--out", "never-written.npz"])
    assert "succeeded in 0 of 2 attempts" in message and not os.path.exists("never-written.npz")


# -- checkpoints that load but are wrong: one schema check before anything uses them -------------------

@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    run_dir = str(tmp_path_factory.mktemp("ckpt") / "run")
    assert cli.main(["--env", "BitFlip", "--no-discrete-bitflip", "--n-bits", "4", "--cycles", "2", "--optim-steps", "3",
                     "--hidden", "16", "--layers", "1", "--test-episodes", "2", "--no-progress", "--epochs", "1",
                     "--run-dir", run_dir]) == 0
    return runlog.load_checkpoint(run_dir)


def crafted(ck: dict) -> dict:
    import torch
    cfg, agent = ck["config"], ck["agent"]
    return {
        "a normaliser of the wrong shape": {**ck, "agent": {**agent, "o_norm": {**agent["o_norm"],
                                                                               "sum": torch.zeros(3, dtype=torch.float64)}}},
        "an unknown HER strategy": {**ck, "config": {**cfg, "her_strategy": "bogus"}},
        "hidden as a string": {**ck, "config": {**cfg, "hidden": "16"}},
        "the learning rate as a string": {**ck, "config": {**cfg, "lr_actor": "1e-3"}},
        "the history as a dict": {**ck, "history": {}},
        "env steps as a string": {**ck, "env_steps": "10"},
        "a device there is none of": {**ck, "config": {**cfg, "device": "tpu"}},
        "demo rows beyond the batch": {**ck, "config": {**cfg, "demos": "x.npz", "demo_rows": 5000}},
    }


@pytest.mark.parametrize("case", list(crafted({"config": {}, "agent": {"o_norm": {}}})))
@pytest.mark.parametrize("mode", ["--play", "--resume", "diagnose"])
def test_a_checkpoint_that_loads_but_is_wrong_is_one_line_in_every_mode(tiny_checkpoint, case, mode, tmp_path, capsys):
    import torch
    import diagnose
    path = str(tmp_path / "crafted.pt")
    torch.save(crafted(tiny_checkpoint)[case], path)
    main, args = (diagnose.main, [path]) if mode == "diagnose" else (None, [mode, path])
    assert "is malformed: its " in cli_error(capsys, main, args)


@pytest.mark.parametrize("drop, says", [("critic", "lacks critic"), ("workers", "lacks its replay buffers")])
def test_a_partial_checkpoint_is_refused_for_resume_and_diagnosis(tiny_checkpoint, drop, says, tmp_path, capsys):
    import torch
    import diagnose
    ck = tiny_checkpoint
    partial = {**ck, "agent": {k: v for k, v in ck["agent"].items() if k != drop}} if drop == "critic" else \
        {k: v for k, v in ck.items() if k != drop}
    path = str(tmp_path / "partial.pt")
    torch.save(partial, path)
    assert says in cli_error(capsys, None, ["--resume", path])
    assert "checkpoint" in cli_error(capsys, diagnose.main, [path])


def test_a_diverging_run_writes_nothing_outside_its_run_folder(tmp_path):
    """Its NaN actions make MuJoCo warn: once on stderr, never into a MUJOCO_LOG.TXT in the working directory."""
    out = subprocess.run([sys.executable, os.path.join(ROOT, "oe.py"), "--env", "FetchReach", "--epochs", "1", "--cycles",
                          "2", "--optim-steps", "2", "--test-episodes", "1", "--lr-actor", "1e18", "--no-progress",
                          "--run-dir", str(tmp_path / "run")], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 1 and out.stderr.splitlines()[-1].startswith("error: epoch 1: ")
    assert out.stderr.count("warning: MuJoCo: ") <= 2 and "Traceback" not in out.stderr
    assert sorted(os.listdir(tmp_path)) == ["run"]


@pytest.mark.parametrize("args, says", [
    (["--play", "runs/x", "--hidden", "64"], "--play tests a saved policy as it was trained; --hidden does not apply"),
    (["--play", "runs/x", "--demos", "none"], "--demos does not apply"),
    (["--play", "runs/x", "--run-dir", "elsewhere"], "--run-dir does not apply"),
    (["--bc-only", "--lambda1", "0.1"], "--bc-only has no RL term, so --lambda1"),
    (["--run-dir", " "], "--run-dir names no folder"),
])
def test_a_combination_that_cannot_mean_what_it_says_is_refused_in_one_line(args, says, capsys):
    assert says in cli_error(capsys, None, args)


def test_describe_writes_nothing_so_it_takes_no_output(capsys, pick_file):
    assert "--describe only reads a demo file" in cli_error(capsys, demos.main, ["--describe", pick_file, "--out", "x.npz"])


@pytest.mark.parametrize("flag", [["--her-strategy", "future"], ["--her-k", 8]])
def test_a_her_setting_beside_no_her_is_harmless_and_said_in_one_warning_line(flag, capsys):
    """--recipe bitflip --no-her, DQN alone beside DQN + HER, keeps the recipe's --her-strategy: harmless."""
    cfg = cli.config_from_args({"env": "FetchReach", "her": False, flag[0][2:].replace("-", "_"): flag[1]})
    assert not cfg.her
    assert capsys.readouterr().err == (f"warning: {flag[0]} sets HER's relabelling, which --no-her turns off: it has "
                                       "no effect here\n")


def test_a_demo_file_of_no_episodes_is_one_line_not_a_success_of_nan(capsys, pick_file, tmp_path):
    d = demo_file.load(pick_file, PICK, envs.env_dims(envs.make_env(oe.Config(env="FetchPickAndPlace", demos="none"))))
    arrays = {"obs": d.o[:0], "achieved_goal": d.ag[:0], "desired_goal": d.g[:0], "actions": d.u[:0],
              "success": d.success[:0], **{k: v[:0] for k, v in d.states.items()}}
    demos.save(str(tmp_path / "zero.npz"), arrays, d.meta)
    assert "holds no episodes" in cli_error(capsys, demos.main, ["--describe", str(tmp_path / "zero.npz")])


def test_a_demo_file_with_two_members_of_one_name_is_refused(capsys, pick_file, tmp_path):
    import shutil
    path = str(tmp_path / "twice.npz")
    shutil.copy(pick_file, path)
    with zipfile.ZipFile(path, "a") as archive, zipfile.ZipFile(pick_file) as original:
        archive.writestr("obs", original.read("obs.npy"))
    assert "holds two members named 'obs'" in cli_error(capsys, demos.main, ["--describe", path])


def test_a_bare_pickle_is_one_line_without_torchs_warnings_or_its_unsafe_advice(tmp_path):
    import pickle
    path = tmp_path / "p4.pt"
    path.write_bytes(pickle.dumps({"format": 1, "x": [1, 2]}, protocol=4))
    out = subprocess.run([sys.executable, os.path.join(ROOT, "oe.py"), "--play", str(path)], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 2
    assert one_error_line(out.stderr) == f"error: cannot read checkpoint {path}: not a zip archive as torch.save writes"


@pytest.mark.parametrize("mode", ["play", "resume", "diagnose"])
def test_a_checkpoint_with_compressed_members_is_refused_before_anything_is_unpacked(tiny_checkpoint, tmp_path, capsys,
                                                                                     mode):
    """torch.save never compresses, so a checkpoint unpacks to its size on disk; deflated members (a few MB of
    zeros can unpack to GB) are refused from the zip directory alone."""
    import torch
    import diagnose
    plain, bomb = str(tmp_path / "plain.pt"), str(tmp_path / "bomb.pt")
    torch.save(tiny_checkpoint, plain)
    with zipfile.ZipFile(plain) as src, zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as dst:
        for member in src.infolist():
            dst.writestr(member.filename, src.read(member.filename))
    main, argv = (diagnose.main, [bomb]) if mode == "diagnose" else (None, [f"--{mode}", bomb])
    assert "holds compressed members" in cli_error(capsys, main, argv)


def test_resuming_into_a_read_only_run_folder_is_one_line_before_tensorboards_thread_starts(good_run, tmp_path,
                                                                                          capsys, monkeypatch):
    """A read-only file system (emulated: every new file in the run folder is refused as EROFS would refuse it)
    is refused before TensorBoard's writer thread starts, which would otherwise fail on its own with a traceback."""
    import builtins
    import shutil
    import threading
    run = tmp_path / "run"
    shutil.copytree(good_run, run)
    real_open = builtins.open

    def read_only_open(file, mode="r", *args, **kwargs):
        if str(file).startswith(str(run)) and any(c in mode for c in "wax+"):
            raise OSError(30, "Read-only file system")
        return real_open(file, mode, *args, **kwargs)
    monkeypatch.setattr(builtins, "open", read_only_open)
    threads = threading.active_count()
    assert cli_error(capsys, None, ["--resume", str(run), "--epochs", "2"]) == \
        f"error: cannot write the checkpoint {run}/checkpoint.pt: Read-only file system"
    assert threading.active_count() == threads
