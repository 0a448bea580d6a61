"""Opening a demonstration file is as safe as opening a CSV: no code in it ever runs, every damaged
or mismatched file ends in one line naming the problem, and good files load exactly."""
import json
import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import demo_file
import demos
import envs
import oe
from npz_edits import rewrite

PICK = "FetchPickAndPlace-v4"
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def pick_file(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("demos") / "pick.npz")
    demos.save(path, *demos.record(PICK, 2, seed=3))
    return path


@pytest.fixture(scope="module")
def pick_dims():
    return envs.env_dims(envs.make_env(oe.Config(env="FetchPickAndPlace", demos="none")))


@pytest.fixture(scope="module")
def baselines_file(pick_file, pick_dims, tmp_path_factory):
    return write_baselines(demos.load(pick_file, PICK, pick_dims), str(tmp_path_factory.mktemp("b") / "base.npz"))


def write_baselines(d, path, extra=None):
    """d in OpenAI baselines' layout: obs and info are object arrays of per-step dicts (pickled)."""
    E, T = d.u.shape[:2]
    obs, info = np.empty((E, T + 1), object), np.empty((E, T), object)
    for e in range(E):
        for t in range(T + 1):
            obs[e, t] = {"observation": d.o[e, t], "achieved_goal": d.ag[e, t], "desired_goal": d.g[e, min(t, T - 1)]}
        for t in range(T):
            info[e, t] = {"is_success": np.array(float(d.success[e] and t == T - 1))}
    if extra is not None:
        info[0, 0]["note"] = extra
    np.savez(path, obs=obs, acs=d.u, info=info)
    return path


class WritesAFile:
    """Unpickles to os.system("touch MARKER"): what a hostile demo file would hide in an object array."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


# -- no code runs from a demo file ---------------------------------------------------------------

def test_a_baselines_file_whose_pickle_runs_a_shell_command_is_refused_and_the_command_never_runs(
        pick_file, pick_dims, tmp_path):
    marker = tmp_path / "pwned"
    evil = write_baselines(demos.load(pick_file, PICK, pick_dims), str(tmp_path / "evil.npz"),
                           extra=WritesAFile(marker))
    with pytest.raises(demo_file.DemoFileError) as e:
        demos.load(evil, PICK, pick_dims)
    assert "posix.system" in str(e.value) or "os.system" in str(e.value)
    assert "\n" not in str(e.value)
    assert not marker.exists()


def test_the_same_through_the_command_line_exits_with_one_line_and_no_side_effect(pick_file, pick_dims, tmp_path):
    marker = tmp_path / "pwned"
    evil = write_baselines(demos.load(pick_file, PICK, pick_dims), str(tmp_path / "evil.npz"),
                           extra=WritesAFile(marker))
    out = subprocess.run([sys.executable, os.path.join(ROOT, "oe.py"), "--demos", evil, "--n-demos", "2",
                          "--no-resets", "--run-dir", str(tmp_path / "run")],
                         capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert out.returncode == 2 and out.stderr.startswith("error: ") and out.stderr.count("\n") == 1
    assert not marker.exists() and not (tmp_path / "run").exists()


def test_a_pickle_hidden_in_the_projects_own_layout_never_runs(pick_file, pick_dims, tmp_path):
    marker = tmp_path / "pwned"
    with np.load(pick_file, allow_pickle=False) as f:
        data = {k: f[k] for k in f.files}
    evil_obs = np.empty(2, object)
    evil_obs[0], evil_obs[1] = WritesAFile(marker), data["obs"][0]
    np.savez(tmp_path / "evil.npz", **{**data, "obs": evil_obs})
    with pytest.raises(demo_file.DemoFileError, match="refused"):
        demos.load(str(tmp_path / "evil.npz"), PICK, pick_dims)
    assert not marker.exists()


@pytest.mark.parametrize("payload", [eval, exec, getattr, __import__, zipfile.ZipFile])
def test_every_global_but_numpys_array_reconstruction_is_refused_by_name(pick_file, pick_dims, tmp_path, payload):
    class Calls:
        def __reduce__(self):
            return (payload, ("1",))
    path = write_baselines(demos.load(pick_file, PICK, pick_dims), str(tmp_path / "p.npz"), extra=Calls())
    with pytest.raises(demo_file.DemoFileError, match=f"asks for .*{payload.__name__}.*refused"):
        demos.load(path, PICK, pick_dims)


def test_a_real_baselines_file_still_imports_exactly(pick_file, pick_dims, baselines_file):
    ours, theirs = demos.load(pick_file, PICK, pick_dims), demos.load(baselines_file, PICK, pick_dims)
    for k in ("o", "ag", "g", "u", "success"):
        np.testing.assert_array_equal(getattr(theirs, k), getattr(ours, k))
    assert theirs.states is None and theirs.meta == {"format": "openai-baselines-her"}


def test_a_baselines_file_pickled_with_protocol_2_and_numpy_1_names_imports(pick_file, pick_dims, tmp_path):
    """Older files: protocol 2 writes raw bytes through _codecs.encode, numpy 1 under numpy.core."""
    path = write_baselines(demos.load(pick_file, PICK, pick_dims), str(tmp_path / "new.npz"))
    with np.load(path, allow_pickle=True) as f:
        arrays = {k: f[k] for k in f.files}
    with zipfile.ZipFile(tmp_path / "old.npz", "w") as z:
        for k, a in arrays.items():
            z.writestr(f"{k}.npy", npy_bytes_numpy1_protocol2(a))
    d = demos.load(str(tmp_path / "old.npz"), PICK, pick_dims)
    np.testing.assert_array_equal(d.u, demos.load(pick_file, PICK, pick_dims).u)


def npy_bytes_numpy1_protocol2(a):
    import io
    import pickle
    buf = io.BytesIO()
    np.lib.format.write_array(buf, a, version=(1, 0), allow_pickle=True)
    if not a.dtype.hasobject:
        return buf.getvalue()
    header = buf.getvalue()[:buf.getvalue().index(b"\n") + 1]
    body = pickle.dumps(a, protocol=2).replace(b"numpy._core.multiarray", b"numpy.core.multiarray")
    assert b"_codecs" in body
    return header + body


# -- demos checked against the env ---------------------------------------------------------------

def test_actions_outside_the_action_space_are_refused_but_float_rounding_is_not(pick_file, pick_dims, tmp_path):
    bad = rewrite(pick_file, tmp_path / "bad.npz", actions=lambda a: a * 5.0)
    with pytest.raises(demo_file.DemoFileError, match=r"outside the action space \[-1, 1\]"):
        demos.load(bad, PICK, pick_dims)
    rounding = rewrite(pick_file, tmp_path / "ok.npz",
                       actions=lambda a: np.clip(a, -1, 1) * (1 + demo_file.ACTION_TOLERANCE / 2))
    assert len(demos.load(rounding, PICK, pick_dims).u) == 2


@pytest.mark.parametrize("key, change, message", [
    ("desired_goal", lambda g: np.where(np.arange(g.size).reshape(g.shape) == 3, np.inf, g), "NaN or infinite"),
    ("achieved_goal", lambda g: g * np.nan, "NaN or infinite"),
    ("obs", lambda o: o.astype(str), "not numbers"),
    ("meta", np.array("{not json"), "not a JSON object"),
    ("success", np.array(True), "success has shape"),
])
def test_goals_and_observations_must_be_finite_numbers(pick_file, pick_dims, tmp_path, key, change, message):
    bad = rewrite(pick_file, tmp_path / "bad.npz", **{key: change})
    with pytest.raises(demo_file.DemoFileError, match=message):
        demos.load(bad, PICK, pick_dims)


def test_episodes_of_another_length_than_the_envs_horizon_are_refused_naming_both(pick_file, pick_dims, tmp_path):
    bad = rewrite(pick_file, tmp_path / "short.npz", actions=lambda a: a[:, :40], obs=lambda o: o[:, :41],
                  achieved_goal=lambda g: g[:, :41], desired_goal=lambda g: g[:, :40])
    with pytest.raises(demo_file.DemoFileError, match="episodes have 40 steps, FetchPickAndPlace-v4's horizon is 50"):
        demos.load(bad, PICK, pick_dims)


# -- fuzzing: random bytes, truncations and mutations end in one line or a valid load -----------

FUZZ_EXAMPLES = 40      # per property in CI: each load of a mutated archive takes a few milliseconds


def load_outcome(path, dims):
    """'ok' or 'error'; anything else (an exception that is not a UsageError) fails the test."""
    try:
        demos.load(path, PICK, dims)
        return "ok"
    except demo_file.DemoFileError as e:
        assert "\n" not in str(e) and str(e)
        return "error"


fuzz = settings(max_examples=FUZZ_EXAMPLES, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])


@fuzz
@given(st.binary(max_size=4096))
def test_random_bytes_are_refused_in_one_line(tmp_path, pick_dims, blob):
    path = tmp_path / "random.npz"
    path.write_bytes(blob)
    assert load_outcome(str(path), pick_dims) == "error"


@pytest.mark.parametrize("which", ["ours", "baselines"])
@fuzz
@given(data=st.data())
def test_truncated_and_mutated_files_end_in_one_line_or_a_valid_load(pick_file, baselines_file, pick_dims, tmp_path,
                                                                     which, data):
    src = open(pick_file if which == "ours" else baselines_file, "rb").read()
    blob = bytearray(src[:data.draw(st.integers(0, len(src)), label="cut")])
    for _ in range(data.draw(st.integers(0, 8), label="mutations")):
        if blob:
            blob[data.draw(st.integers(0, len(blob) - 1))] = data.draw(st.integers(0, 255))
    path = tmp_path / "mutated.npz"
    path.write_bytes(bytes(blob))
    load_outcome(str(path), pick_dims)


@pytest.mark.parametrize("which", ["ours", "baselines"])
@fuzz
@given(data=st.data())
def test_mutated_array_members_inside_a_valid_archive_end_in_one_line_or_a_valid_load(
        pick_file, baselines_file, pick_dims, tmp_path, which, data):
    """Byte mutations inside one .npy member, the archive itself rebuilt intact: what gets past zip's CRC."""
    src = pick_file if which == "ours" else baselines_file
    with zipfile.ZipFile(src) as z:
        members = {n: z.read(n) for n in z.namelist()}
    name = data.draw(st.sampled_from(sorted(members)), label="member")
    blob = bytearray(members[name])
    for _ in range(data.draw(st.integers(1, 8), label="mutations")):
        blob[data.draw(st.integers(0, min(len(blob) - 1, 400)))] = data.draw(st.integers(0, 255))
    path = tmp_path / "mutated.npz"
    with zipfile.ZipFile(path, "w") as z:
        for n, b in members.items():
            z.writestr(n, bytes(blob) if n == name else b)
    load_outcome(str(path), pick_dims)


@settings(max_examples=15, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(episodes=st.integers(1, 5), seed=st.integers(0, 2**31 - 1))
def test_a_demo_file_round_trips_for_any_number_of_episodes(pick_dims, tmp_path, episodes, seed):
    rng = np.random.default_rng(seed)
    T, o, g, u = pick_dims["T"], pick_dims["o"], pick_dims["g"], pick_dims["u"]
    arrays = {"obs": rng.normal(size=(episodes, T + 1, o)).astype(np.float32),
              "achieved_goal": rng.normal(size=(episodes, T + 1, g)).astype(np.float32),
              "desired_goal": rng.normal(size=(episodes, T, g)).astype(np.float32),
              "actions": rng.uniform(-1, 1, (episodes, T, u)).astype(np.float32),
              "success": rng.random(episodes) < 0.5,
              "qpos": rng.normal(size=(episodes, T + 1, 7)), "qvel": rng.normal(size=(episodes, T + 1, 6)),
              "mocap_pos": rng.normal(size=(episodes, T + 1, 1, 3)), "mocap_quat": rng.normal(size=(episodes, T + 1, 1, 4))}
    path = str(tmp_path / f"rt{episodes}.npz")
    meta = {"env_id": PICK, "seed": seed}
    demos.save(path, arrays, meta)
    d = demos.load(path, PICK, pick_dims)
    for k, v in (("o", "obs"), ("ag", "achieved_goal"), ("g", "desired_goal"), ("u", "actions"), ("success", "success")):
        np.testing.assert_array_equal(getattr(d, k), arrays[v])
    for k in demo_file.STATE_KEYS:
        np.testing.assert_array_equal(d.states[k], arrays[k])
    assert d.meta == meta and json.loads(json.dumps(d.meta)) == meta
