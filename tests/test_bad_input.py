"""Bad input, tried as a careless user and as an attacker would: every case ends in one line starting
`error:`, exit status 2 (1 for a run that cannot go on), no traceback, bounded memory, and nothing in a
run directory created or changed."""
import json
import os
import subprocess
import sys
import tracemalloc
import zipfile

import numpy as np
import pytest

import cli
import demo_file
import demos
import oe

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PICK = "FetchPickAndPlace-v4"


@pytest.fixture(scope="module")
def pick_env():
    return oe.make_env(oe.Config(env="FetchPickAndPlace", demos="none"))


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


def rewrite(src, dst, **changes):
    with np.load(src, allow_pickle=False) as f:
        data = {k: f[k] for k in f.files}
    for k, v in changes.items():
        data[k] = v(data[k]) if callable(v) else v
    np.savez(dst, **data)
    return str(dst)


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
    dims, states = oe.env_dims(env), oe.sim_state_shapes(env)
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
    d = demo_file.load(path, PICK, oe.env_dims(pick_env), episodes=2, state_shapes=oe.sim_state_shapes(pick_env))
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert len(d.u) == 2 and d.states["qpos"].shape[0] == 2
    assert peak < unpacked / 1000                                  # two episodes' worth, not 20,000


def test_asking_for_more_demos_than_a_file_holds_is_refused_before_reading(tmp_path, pick_env):
    path = str(tmp_path / "few.npz")
    compressed_zeros_npz(path, pick_shapes(3, pick_env), {"env_id": PICK})
    with pytest.raises(demo_file.DemoFileError, match="--n-demos 5, but .* holds only 3"):
        demo_file.load(path, PICK, oe.env_dims(pick_env), episodes=5)


def test_a_huge_meta_entry_is_refused_unread(tmp_path, pick_file, pick_env):
    bad = rewrite(pick_file, tmp_path / "meta.npz", meta=np.array("x" * (demo_file.MAX_META_BYTES + 1)))
    with pytest.raises(demo_file.DemoFileError, match="meta entry"):
        demo_file.load(bad, PICK, oe.env_dims(pick_env), episodes=1)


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
    with pytest.raises(oe.UsageError, match=words):
        oe.demos_for_run(cfg, oe.env_dims(pick_env), state_shapes=oe.sim_state_shapes(pick_env))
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
        raise oe.UsageError("first\nsecond\r\x1b[2Jthird")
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
