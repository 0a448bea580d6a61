"""Demonstrations travel as Minari datasets too: `python demos.py --to-minari NAME` writes one (with the
simulator states that resets need), `python oe.py --demos minari:NAME` trains from it exactly as from
the .npz, and a dataset without states trains only with --no-resets. Everything stays local: the
datasets live under MINARI_DATASETS_PATH (a temporary folder here) and nothing is downloaded."""
import json
import os

import numpy as np
import pytest
import torch

import cli
import demo_file
import demos
import envs
import errors
import oe

PICK = "FetchPickAndPlace-v4"


@pytest.fixture(autouse=True)
def local_minari_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))


@pytest.fixture(scope="module")
def pick_file(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("demos") / "pick.npz")
    demos.save(path, *demos.record(PICK, 3, seed=5))
    return path


def tiny(demos_source, **changes):
    return oe.Config(**{**dict(env="FetchPickAndPlace", demos=demos_source, n_demos=3, epochs=1, cycles=2,
                               optim_steps=3, batch_size=32, demo_rows=8, hidden=16, layers=1, test_episodes=1,
                               reset_prob=0.5, seed=11, progress=False), **changes})


def test_a_minari_copy_holds_exactly_the_demo_files_arrays_states_and_meta(pick_file):
    dims = envs.env_dims(envs.make_env(oe.Config(env="FetchPickAndPlace", demos="none")))
    assert demos.main(["--env", "FetchPickAndPlace", "--from", pick_file, "--to-minari", "oe/pick-v0"]) == 0
    npz, mini = demo_file.load(pick_file, PICK, dims), demo_file.load("minari:oe/pick-v0", PICK, dims)
    for key in ("o", "ag", "g", "u", "success"):
        np.testing.assert_array_equal(getattr(mini, key), getattr(npz, key))
        assert getattr(mini, key).dtype == getattr(npz, key).dtype
    for key in demo_file.STATE_KEYS:
        np.testing.assert_array_equal(mini.states[key], npz.states[key])
    assert mini.meta == npz.meta


def test_the_minari_dataset_is_an_ordinary_one_with_rewards_and_per_step_success(pick_file):
    import minari
    demos.main(["--env", "FetchPickAndPlace", "--from", pick_file, "--to-minari", "oe/pick-v0"])
    dataset = minari.load_dataset("oe/pick-v0")
    episode = next(dataset.iterate_episodes())
    T = demo_file.load(pick_file, PICK, envs.env_dims(envs.make_env(oe.Config(env="FetchPickAndPlace",
                                                                           demos="none")))).u.shape[1]
    assert dataset.total_episodes == 3 and len(episode) == T
    assert episode.truncations[-1] and not episode.terminations.any()
    assert set(np.unique(episode.rewards)) <= {-1.0, 0.0}
    assert episode.infos["is_success"].shape == (T + 1,) and episode.infos["is_success"][-1]
    assert dataset.spec.env_spec.id == PICK


def test_training_from_the_minari_copy_sees_the_same_minibatches_as_from_the_npz(pick_file):
    demos.main(["--env", "FetchPickAndPlace", "--from", pick_file, "--to-minari", "oe/pick-v0"])
    runs = [oe.Run(tiny(source)) for source in (pick_file, "minari:oe/pick-v0")]
    for run in runs:
        run.train_epoch()           # rollouts with demo resets, normaliser, updates
    batches = [oe.sample_minibatch(run.cfg, run.buffer, run.demo_buf, run.reward_fn, np.random.default_rng(0))
               for run in runs]
    for key in batches[0]:
        np.testing.assert_array_equal(batches[0][key], batches[1][key])
    for a, b in zip(runs[0].agent.actor.parameters(), runs[1].agent.actor.parameters()):
        assert torch.equal(a, b)


def test_a_dataset_without_simulator_states_trains_with_no_resets_and_is_refused_with_resets(pick_file):
    dims = envs.env_dims(envs.make_env(oe.Config(env="FetchPickAndPlace", demos="none")))
    d = demo_file.load(pick_file, PICK, dims)
    stateless = demo_file.Demos(d.o, d.ag, d.g, d.u, d.success, None, d.meta)
    demos.to_minari("oe/stateless-v0", PICK, stateless)
    oe.Run(tiny("minari:oe/stateless-v0", resets=False)).train_epoch()
    with pytest.raises(errors.UsageError, match="no simulator states.*--no-resets"):
        oe.Run(tiny("minari:oe/stateless-v0"))


def test_missing_and_existing_names_and_another_envs_dataset_are_one_line_errors(pick_file, capsys, tmp_path):
    assert cli.cli(demos.main, ["--env", "FetchPickAndPlace", "--from", pick_file, "--to-minari", "oe/pick-v0"]) == 0
    assert cli.cli(demos.main, ["--env", "FetchPickAndPlace", "--from", pick_file, "--to-minari", "oe/pick-v0"]) == 2
    assert "exists already" in capsys.readouterr().err
    for args, words in [(["--env", "FetchPickAndPlace", "--demos", "minari:oe/none-v0"], "no local Minari dataset"),
                        (["--env", "FetchPush", "--demos", "minari:oe/pick-v0"], "made on FetchPickAndPlace-v4")]:
        assert cli.cli(cli.main, args + ["--epochs", "1", "--run-dir", str(tmp_path / "run")]) == 2
        err = capsys.readouterr().err.strip()
        assert words in err and len(err.splitlines()) == 1, err


def test_a_dataset_that_would_construct_its_env_to_be_read_is_refused(pick_file):
    demos.main(["--env", "FetchPickAndPlace", "--from", pick_file, "--to-minari", "oe/pick-v0"])
    meta_path = os.path.join(os.environ["MINARI_DATASETS_PATH"], "oe", "pick-v0", "data", "metadata.json")
    with open(meta_path) as f:
        meta = json.load(f)
    del meta["observation_space"]           # Minari would gym.make the spec's entry point to recover it
    with open(meta_path, "w") as f:
        json.dump(meta, f)
    dims = envs.env_dims(envs.make_env(oe.Config(env="FetchPickAndPlace", demos="none")))
    with pytest.raises(demo_file.DemoFileError, match="does not record its observation and action spaces"):
        demo_file.load("minari:oe/pick-v0", PICK, dims)


@pytest.mark.parametrize("env", ["FetchStack2", "FetchStack3"])
def test_a_stacking_minari_dataset_round_trips_and_trains(env, tmp_path):
    gid = envs.env_id(env)
    path = str(tmp_path / "stack.npz")
    demos.save(path, *demos.record(gid, 2, seed=5))
    name = f"oe/{env.lower()}-v0"
    assert demos.main(["--env", env, "--from", path, "--to-minari", name]) == 0
    dims = envs.env_dims(envs.make_env(oe.Config(env=env, demos="none")))
    npz, mini = demo_file.load(path, gid, dims), demo_file.load("minari:" + name, gid, dims)
    for key in ("o", "ag", "g", "u", "success"):
        np.testing.assert_array_equal(getattr(mini, key), getattr(npz, key))
    for key in demo_file.STATE_KEYS:
        np.testing.assert_array_equal(mini.states[key], npz.states[key])
    cfg = tiny("minari:" + name, env=env, n_demos=2, cycles=1, run_dir=str(tmp_path / "run"))
    assert oe.train(cfg).env_steps == dims["T"] * cfg.num_envs


def test_a_failed_minari_export_leaves_no_folder_behind(pick_file, tmp_path, monkeypatch):
    import minari

    def fail(*args, **kwargs):
        os.makedirs(os.path.join(os.environ["MINARI_DATASETS_PATH"], "oe", "pick-v0", "data"))
        raise OSError(28, "No space left on device")
    monkeypatch.setattr(minari, "create_dataset_from_buffers", fail)
    with pytest.raises(demo_file.DemoFileError, match="nothing was left behind"):
        demos.main(["--env", "FetchPickAndPlace", "--from", pick_file, "--to-minari", "oe/pick-v0"])
    assert not os.path.exists(os.path.join(os.environ["MINARI_DATASETS_PATH"], "oe"))
    monkeypatch.undo()
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    assert demos.main(["--env", "FetchPickAndPlace", "--from", pick_file, "--to-minari", "oe/pick-v0"]) == 0


def test_a_dataset_whose_metadata_miscounts_its_episodes_is_refused_before_minari_reads_it(pick_file, capsys):
    """Minari makes an index array of the declared count before reading: 300 million would be 2.4 GB."""
    assert cli.cli(demos.main, ["--env", "FetchPickAndPlace", "--from", pick_file, "--to-minari", "oe/count-v0"]) == 0
    meta_path = os.path.join(os.environ["MINARI_DATASETS_PATH"], "oe", "count-v0", "data", "metadata.json")
    with open(meta_path) as f:
        meta = json.load(f)
    meta["total_episodes"] = 300_000_000
    with open(meta_path, "w") as f:
        json.dump(meta, f)
    with pytest.raises(demo_file.DemoFileError, match="declares 300000000 episodes, its data holds"):
        demo_file.load("minari:oe/count-v0", PICK, envs.env_dims(envs.make_env(oe.Config(env="FetchPickAndPlace",
                                                                                         demos="none"))))


def test_an_episode_array_longer_than_its_episode_is_refused_from_the_hdf5_header(pick_file):
    import h5py
    assert cli.cli(demos.main, ["--env", "FetchPickAndPlace", "--from", pick_file, "--to-minari", "oe/long-v0"]) == 0
    data = os.path.join(os.environ["MINARI_DATASETS_PATH"], "oe", "long-v0", demo_file.MINARI_DATA_FILE)
    with h5py.File(data, "a") as f:     # declared, never written: gigabytes of fill value on reading
        f["episode_0"].create_dataset("infos/huge", shape=(10_000_000, 64), dtype="f8", chunks=True, compression="gzip")
    with pytest.raises(demo_file.DemoFileError, match="episode 0's infos/huge has shape"):
        demo_file.load("minari:oe/long-v0", PICK, envs.env_dims(envs.make_env(oe.Config(env="FetchPickAndPlace",
                                                                                        demos="none"))))


def test_a_disk_without_room_for_the_next_part_is_one_line_before_hdf5_fills_it(pick_file, monkeypatch):
    """HDF5 on a full disk can crash the process and leave a dataset that blocks its name: the room for each
    part is checked before it is written."""
    import collections
    import shutil
    usage = collections.namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda folder: usage(1 << 30, (1 << 30) - (1 << 20), 1 << 20))
    with pytest.raises(demo_file.DemoFileError, match="not enough free space .* nothing was left behind"):
        demos.main(["--env", "FetchPickAndPlace", "--from", pick_file, "--to-minari", "oe/full-v0"])
    assert not os.path.exists(os.path.join(os.environ["MINARI_DATASETS_PATH"], "oe"))


def test_a_datasets_folder_that_is_a_file_or_read_only_is_one_line(pick_file, tmp_path, monkeypatch, capsys):
    a_file = tmp_path / "a-file"
    a_file.write_text("")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(a_file))
    dims = envs.env_dims(envs.make_env(oe.Config(env="FetchPickAndPlace", demos="none")))
    for read in (lambda: demos.main(["--env", "FetchPickAndPlace", "--from", pick_file, "--to-minari", "oe/x-v0"]),
                 lambda: demo_file.load("minari:oe/x-v0", PICK, dims)):
        with pytest.raises(demo_file.DemoFileError, match=f"cannot use the Minari datasets folder {a_file}: it is a file"):
            read()
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    monkeypatch.setattr(os, "access", lambda path, mode: False)        # as a read-only mount answers
    with pytest.raises(demo_file.DemoFileError, match="cannot write the Minari dataset oe/x-v0: .* is read-only"):
        demos.main(["--env", "FetchPickAndPlace", "--from", pick_file, "--to-minari", "oe/x-v0"])
