"""Demonstration files: the format `oe.py` learns from, its checks, and the safe import of OpenAI
baselines' files and Minari datasets. A leaf module (numpy and the standard library; minari only inside
the two functions that need it), so that oe.py, which loads demonstrations, and demos.py, which records
them, both import it and nothing imports back.

File format (numpy .npz, every entry a plain array, loadable with allow_pickle=False):
    obs            (E, T+1, |o|)  float32   observation["observation"] at t = 0..T
    achieved_goal  (E, T+1, |g|)  float32
    desired_goal   (E, T,   |g|)  float32   the goal in force at each step
    actions        (E, T,   |a|)  float32
    success        (E,)           bool      is_success at the last step
    qpos           (E, T+1, nq)   float64   simulator state at every step, which resets need:
    qvel           (E, T+1, nv)   float64     joint positions and velocities,
    mocap_pos      (E, T+1, m, 3) float64     and the pose of the m mocap bodies
    mocap_quat     (E, T+1, m, 4) float64     (the goal is desired_goal)
    meta           ()             str       JSON: env_id, horizon, demonstrator, seed, attempts,
                                            demonstrator success rate, package versions
OpenAI baselines HER demo files (`obs`, `acs`, `info`: arrays of per-step dicts) are imported too;
they hold no simulator state, so resets to demo states are refused for them.

Minari datasets (Farama's offline-data format; `--demos minari:NAME` reads the local dataset NAME):
the episodes' Dict observations, actions and rewards as Minari stores them, the simulator states and
is_success as per-step infos (T+1 rows, the first from the reset), and this file's meta as the
dataset's `oe_demo_meta` entry. `minari` is imported only where a dataset is read or written.

Last, the simulator states themselves: reading one from an env (get_sim_state, what a demonstrator
records) and putting an env back in one (set_sim_state, what a reset to a demo state does).
"""
from __future__ import annotations

import codecs
import contextlib
import json
import os
import pickle
import re
import shutil
import warnings
import zipfile
from dataclasses import dataclass

import numpy as np

CHUNK_EPISODES = 500              # what reads a whole demo file holds this many episodes at a time
MINARI_PREFIX = "minari:"         # --demos minari:NAME names a local Minari dataset, not a file
MINARI_META_KEY = "oe_demo_meta"  # the dataset metadata entry that holds a demo file's meta (JSON)
DEMO_SEED = 2018                  # the cached demos of `--demos auto` are always made from this seed
CACHE_DIR = "demos"
ACTION_LIMIT = 1.0                # every env here acts in [-1, 1]^|A|, the range of the actor's tanh
ACTION_TOLERANCE = 1e-3           # demo actions may overshoot that by float rounding, not by more
STATE_KEYS = ("qpos", "qvel", "mocap_pos", "mocap_quat")
ARRAY_KEYS = ("obs", "achieved_goal", "desired_goal", "actions", "success")
# the envs with a scripted demonstrator in demos.py (a test checks the two agree): `--demos auto` there
SCRIPTED_DEMO_ENVS = ("FetchPickAndPlace-v4", "FetchPush-v4", *(f"FetchStack{n}-v0" for n in range(1, 7)))


class DemoFileError(ValueError):
    """A demonstration file that cannot be used: reported as one line (oe.py and the CLI turn it into
    a UsageError), never a traceback."""


def shown(value) -> str:
    """Text read from a file, as it may appear in a one-line error: itself where it is printable, else
    its repr (newlines and control characters escaped, so it cannot fake a second line)."""
    text = str(value)
    return text if text.isprintable() else repr(text)


def save(path: str, arrays: dict, meta: dict):
    """Atomic write: a tmp file renamed into place, so concurrent runs never see half a file; a failed
    write (disk full, no such folder) is one line and leaves nothing behind."""
    tmp = f"{path}.{os.getpid()}.tmp.npz"
    try:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        np.savez_compressed(tmp, meta=np.array(json.dumps(meta)), **arrays)
        os.replace(tmp, path)
    except OSError as e:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise DemoFileError(f"cannot write demo file {path}: {e.strerror or e}") from None


@dataclass
class Demos:
    """Demonstration episodes in the replay buffer's layout, plus the simulator states for resets."""
    o: np.ndarray            # (E, T+1, |o|)
    ag: np.ndarray           # (E, T+1, |g|)
    g: np.ndarray            # (E, T, |g|)
    u: np.ndarray            # (E, T, |a|)
    success: np.ndarray      # (E,)
    states: dict | None      # STATE_KEYS -> (E, T+1, ...), None for baselines files
    meta: dict

    def shard(self, rank: int, world: int) -> "Demos":
        """Worker `rank` of `world` keeps demonstrations rank, rank + world, ... (all of them in one process)."""
        if world == 1:
            return self
        if len(self.u) < world:
            raise DemoFileError(f"{len(self.u)} demonstrations cannot be split across {world} workers")
        return self.subset(slice(rank, None, world))

    def subset(self, episodes) -> "Demos":
        """The demonstrations selected by `episodes` (a slice or index array)."""
        return Demos(self.o[episodes], self.ag[episodes], self.g[episodes], self.u[episodes], self.success[episodes],
                     None if self.states is None else {k: v[episodes] for k, v in self.states.items()}, self.meta)

    def state_at(self, episode: int, t: int) -> dict:
        if self.states is None:
            raise DemoFileError("these demonstrations carry no simulator states, so resets to demo states "
                                "are impossible; pass --no-resets")
        return {k: v[episode, t] for k, v in self.states.items()}


def load(path: str, gid: str, dims: dict, episodes: int | None = None, state_shapes: dict | None = None) -> Demos:
    """Read and check a demo file (ours or OpenAI baselines') or a local Minari dataset
    (`minari:NAME`); every problem is a one-line DemoFileError. With `episodes`, only the first that
    many are read, after the shapes the file declares are checked against the env: memory stays that
    of the episodes used, whatever the file says it holds. `state_shapes` (STATE_KEYS -> the env's
    shape of each, from demo_file.sim_state_shapes) makes the simulator states fit the env too."""
    return next(chunks(path, gid, dims, episodes, episodes, state_shapes))


def chunks(path: str, gid: str, dims: dict, size: int | None = CHUNK_EPISODES, episodes: int | None = None,
           state_shapes: dict | None = None):
    """The demonstrations of a demo file or `minari:NAME` (the first `episodes`, all when None), `size`
    at a time (all at once when None), each chunk checked as `load` checks them: what reads a whole
    file (demos.py --describe, --from) holds one chunk in memory, whatever the file declares."""
    for i, data in enumerate(_raw_chunks(path, gid, dims, size, episodes, state_shapes)):
        with _one_line(f"demo file {path} is malformed"):   # whatever a damaged file gets past the checks
            yield _checked(data, path, gid, dims, state_shapes, episodes if i == 0 else None)


@contextlib.contextmanager
def _one_line(what: str):
    """Any error but a DemoFileError inside becomes the one-line DemoFileError 'what: Type: message'."""
    try:
        yield
    except DemoFileError:
        raise
    except Exception as e:
        raise DemoFileError(f"{what}: {type(e).__name__}: {e}".splitlines()[0]) from None


def _raw_chunks(path: str, gid: str, dims: dict, size: int | None, episodes: int | None, state_shapes: dict | None):
    """The arrays of `chunks`, unchecked but for what must be known before anything is unpacked."""
    if path.startswith(MINARI_PREFIX):
        dataset_id = path[len(MINARI_PREFIX):]
        with _one_line(f"cannot read Minari dataset {path}"):
            total = minari_episodes(dataset_id)
            stop = total if episodes is None else min(total, episodes)
            for first in range(0, max(stop, 1), size or max(stop, 1)):
                yield read_minari(dataset_id, first, min(stop, first + (size or stop)))
        return
    if not os.path.isfile(path):
        raise DemoFileError(f"no demo file at {path}")
    if not zipfile.is_zipfile(path):
        raise DemoFileError(f"cannot read demo file {path}: not an .npz archive")
    with _one_line(f"cannot read demo file {path}"):
        headers = _npz_headers(path)
        if any(dtype.hasobject for _, _, dtype in headers.values()):
            yield _load_baselines(path)
            return
        if "meta" in headers:               # the env it was made on first: the plainest mismatch
            _meta(next(_npz_rows(path, {"meta": headers["meta"]}, None, None))["meta"], path, gid)
        for k in ARRAY_KEYS + STATE_KEYS:   # numbers of at most 8 bytes, from the headers, before any is read
            if k in headers and (headers[k][2].kind not in "biuf" or headers[k][2].itemsize > 8):
                raise DemoFileError(f"demo file {path}: {k} holds {headers[k][2]} values, not numbers")
        _check_shapes({k: shape for k, (shape, _, _) in headers.items()}, path, gid, dims, state_shapes, episodes)
        yield from _npz_rows(path, headers, episodes, size)


def for_run(demos: str, gid: str, dims: dict, n_demos: int, resets: bool, rank: int = 0, world: int = 1,
            state_shapes: dict | None = None) -> Demos:
    """Worker `rank`'s share of the first n_demos demonstrations of `demos` (a file, minari:NAME, or
    'auto': the cached scripted ones), refused in one line if they do not fit the env or if resets need
    simulator states the source lacks."""
    path = cache_path(gid, n_demos) if demos == "auto" else demos
    if demos == "auto" and not os.path.isfile(path):
        raise DemoFileError(f"no cached scripted demos at {path}; `python oe.py` makes them on first use, as "
                            f"does demos.ensure_cached(cfg)")
    d = load(path, gid, dims, episodes=n_demos, state_shapes=state_shapes)
    if resets:
        d.state_at(0, 0)            # refuses demonstrations without simulator states, in one line
    return d.subset(slice(0, n_demos)).shard(rank, world)


def _npz_headers(path: str) -> dict:
    """key -> (shape, fortran_order, dtype) of every array of an .npz archive, read from the .npy
    headers alone: nothing is decompressed beyond them."""
    headers = {}
    with zipfile.ZipFile(path) as archive:
        for member in archive.namelist():
            key = member[:-4] if member.endswith(".npy") else member
            if key in headers:      # "obs" and "obs.npy", or one name twice: whose data would be read is unclear
                raise DemoFileError(f"demo file {path} holds two members named {key!r}")
            with archive.open(member) as fp:
                headers[key] = _read_npy_header(fp)
    return headers


def _read_npy_header(fp) -> tuple:
    version = np.lib.format.read_magic(fp)
    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
    return read(fp)


MAX_META_BYTES = 1 << 20          # a demo file's JSON meta is a few hundred bytes; refuse a huge one unread


def _npz_rows(path: str, headers: dict, episodes: int | None, size: int | None):
    """The arrays this format uses (ARRAY_KEYS, STATE_KEYS, meta) of the first `episodes` rows (all when
    None), `size` rows at a time (all at once when None), each read as it is decompressed; meta comes whole
    with every chunk, other entries are not read. One chunk reads the members one after another; several
    keep them open side by side, so that none is decompressed twice."""
    keys = [k for k in ARRAY_KEYS + STATE_KEYS if k in headers]
    for key in keys:
        if headers[key][1] and len(headers[key][0]) > 1:
            raise DemoFileError(f"demo file {path}: {key} is stored in Fortran order; save it in C order "
                                f"(numpy's default) so that its episodes can be read one by one")
    total = min((headers[k][0][0] for k in keys), default=0)
    total = total if episodes is None else min(total, episodes)
    rows = lambda key, n: np.empty((n,) + tuple(headers[key][0][1:]), headers[key][2])
    with zipfile.ZipFile(path) as archive, contextlib.ExitStack() as opened:
        names = set(archive.namelist())
        member = lambda key: archive.open(key + ".npy" if key + ".npy" in names else key)

        def read(fp, key: str, array: np.ndarray, header: bool = True) -> np.ndarray:
            if header:
                _read_npy_header(fp)
            return _read_rows(fp, array, path, key, headers[key][0])
        meta = {}
        if "meta" in headers:
            shape, _, dtype = headers["meta"]
            if dtype.itemsize > MAX_META_BYTES or shape != ():
                raise DemoFileError(f"demo file {path}: its meta entry is not one JSON string of at most "
                                    f"{MAX_META_BYTES} bytes")
            with member("meta") as fp:
                meta["meta"] = read(fp, "meta", np.empty((), dtype))
        if size is None or size >= total:
            chunk = {}
            for key in keys:
                with member(key) as fp:
                    chunk[key] = read(fp, key, rows(key, total))
            yield {**meta, **chunk}
            return
        streams = {key: opened.enter_context(member(key)) for key in keys}
        for fp in streams.values():
            _read_npy_header(fp)
        for first in range(0, total, size):
            n = min(size, total - first)
            yield {**meta, **{key: read(fp, key, rows(key, n), header=False) for key, fp in streams.items()}}


def _read_rows(fp, array: np.ndarray, path: str, key: str, shape: tuple) -> np.ndarray:
    """`array` filled from the member stream `fp` (past its header), which must hold that many bytes more."""
    view, done = memoryview(array.reshape(-1).view(np.uint8)), 0
    while done < array.nbytes:
        got = fp.readinto(view[done:])
        if not got:
            raise DemoFileError(f"demo file {path}: {key} ends before its declared shape {shape}")
        done += got
    return array


SIM_STATE_LIMIT = 1e4     # |qpos|, |qvel|, mocap pose: no scene of these tasks comes near (m, rad, per s)


def _check_shapes(shapes: dict, path: str, gid: str, dims: dict, state_shapes: dict | None = None,
                  episodes: int | None = None):
    """The keys and shapes of a demo file (from its headers, before anything is unpacked) against the
    env: whole episodes of its horizon, its sizes of o, g and a, its simulator's state widths, and
    at least `episodes` episodes."""
    missing = [k for k in ARRAY_KEYS + ("meta",) if k not in shapes]
    if missing:
        raise DemoFileError(f"demo file {path} lacks {', '.join(repr(k) for k in missing)}")
    if len(shapes["success"]) != 1:
        raise DemoFileError(f"demo file {path}: success has shape {tuple(shapes['success'])}, not (episodes,)")
    T, E = dims["T"], shapes["success"][0]
    if E == 0:
        raise DemoFileError(f"demo file {path} holds no episodes")
    steps = shapes["actions"][1] if len(shapes["actions"]) == 3 else None
    if steps is not None and steps != T:
        raise DemoFileError(f"demo file {path}: its episodes have {steps} steps, {gid}'s horizon is {T}; "
                            f"demonstrations must be whole episodes of the env they are used on")
    expected = {"obs": (E, T + 1, dims["o"]), "achieved_goal": (E, T + 1, dims["g"]),
                "desired_goal": (E, T, dims["g"]), "actions": (E, T, dims["u"]), "success": (E,)}
    if all(k in shapes for k in STATE_KEYS):
        expected.update({k: (E, T + 1) + tuple(state_shapes[k] if state_shapes else shapes[k][2:])
                         for k in STATE_KEYS})
    for k, shape in expected.items():
        if tuple(shapes[k]) != shape:
            raise DemoFileError(f"demo file {path}: {k} has shape {tuple(shapes[k])}, {gid} needs {shape} "
                                f"(episodes, steps, dims)")
    if episodes is not None and E < episodes:
        raise DemoFileError(f"--n-demos {episodes}, but {path} holds only {E} demonstrations")


def _meta(entry: np.ndarray, path: str, gid: str) -> dict:
    """A demo file's meta entry as a dict, refused if it names another env than gid."""
    try:
        meta = json.loads(str(entry))
        assert isinstance(meta, dict)
    except (ValueError, AssertionError):
        raise DemoFileError(f"demo file {path}: its meta entry is not a JSON object") from None
    if meta.get("env_id", gid) != gid:
        raise DemoFileError(f"demo file {path} was made on {shown(meta['env_id'])}, not {gid}")
    return meta


def _checked(data: dict, path: str, gid: str, dims: dict, state_shapes: dict | None = None,
             episodes: int | None = None) -> Demos:
    """The arrays of a demo file as Demos, once they fit the env: keys, shapes, numbers, action range."""
    missing = [k for k in ARRAY_KEYS + ("meta",) if k not in data]
    if missing:
        raise DemoFileError(f"demo file {path} lacks {', '.join(repr(k) for k in missing)}")
    meta = _meta(data["meta"], path, gid)
    for k in ARRAY_KEYS + tuple(k for k in STATE_KEYS if k in data):
        if data[k].dtype.kind not in "biuf":
            raise DemoFileError(f"demo file {path}: {k} holds {data[k].dtype} values, not numbers")
    _check_shapes({k: v.shape for k, v in data.items()}, path, gid, dims, state_shapes, episodes)
    has_states = all(k in data for k in STATE_KEYS)
    for k in ARRAY_KEYS + (STATE_KEYS if has_states else ()):
        if data[k].dtype.kind == "f" and not np.isfinite(data[k]).all():
            raise DemoFileError(f"demo file {path}: {k} contains NaN or infinite values")
        if k in STATE_KEYS and np.abs(data[k]).max(initial=0.0) > SIM_STATE_LIMIT:
            raise DemoFileError(f"demo file {path}: {k} holds values up to {np.abs(data[k]).max():.3g}, beyond "
                                f"any state of the scene (|x| <= {SIM_STATE_LIMIT:g}); refused before the "
                                f"simulator sees them")
    outside = np.abs(data["actions"]) > ACTION_LIMIT + ACTION_TOLERANCE
    if outside.any():
        raise DemoFileError(f"demo file {path}: {int(outside.any(-1).sum())} actions lie outside the action space "
                            f"[-{ACTION_LIMIT:g}, {ACTION_LIMIT:g}] (largest |a| = {np.abs(data['actions']).max():.3g}); "
                            f"the actor's tanh cannot reach them, so the BC loss could never fall")
    states = {k: data[k] for k in STATE_KEYS} if has_states else None
    return Demos(data["obs"].astype(np.float32), data["achieved_goal"].astype(np.float32),
                 data["desired_goal"].astype(np.float32), data["actions"].astype(np.float32),
                 data["success"].astype(bool), states, meta)


# What a pickled numpy object array of plain values needs, and nothing more: numpy's array and scalar
# reconstruction and dtypes (under numpy 2's and numpy 1's module names), and the bytes codec that
# pickle protocol 2 uses for raw buffers. dict, list, tuple, str, numbers and bools need no global.
SAFE_PICKLE_GLOBALS = {
    **{(m, name): getattr(np._core.multiarray, name) for m in ("numpy._core.multiarray", "numpy.core.multiarray")
       for name in ("_reconstruct", "scalar")},
    ("numpy", "ndarray"): np.ndarray, ("numpy", "dtype"): np.dtype,
    **{(m, "dtype"): np.dtype for m in ("numpy._core.multiarray", "numpy.core.multiarray")},
    ("_codecs", "encode"): codecs.encode,
}


class RefusedPickle(Exception):
    """A pickle asked for a global that is not in SAFE_PICKLE_GLOBALS."""


class SafeUnpickler(pickle.Unpickler):
    """Unpickles numpy arrays of plain values; any other global (os.system, eval, a class) is
    refused before it is looked up, so no code in the file can run."""

    def find_class(self, module: str, name: str):
        if (module, name) not in SAFE_PICKLE_GLOBALS:
            raise RefusedPickle(f"{module}.{name}")
        return SAFE_PICKLE_GLOBALS[module, name]


MAX_PICKLED_BYTES = 256 << 20    # a baselines file is unpickled whole: 100 episodes of Fetch are a few MB


def _read_npz_safely(path: str) -> dict:
    """Every array of an .npz archive; object arrays are unpickled by SafeUnpickler only, and only when the
    archive's members unpack to at most MAX_PICKLED_BYTES (read from its directory: a pickle cannot be read
    in parts, and a few MB of deflated pickle can unpack to GB)."""
    arrays = {}
    with zipfile.ZipFile(path) as archive:
        unpacked = sum(m.file_size for m in archive.infolist())
        if unpacked > MAX_PICKLED_BYTES:
            raise DemoFileError(f"demo file {path} holds pickled objects that unpack to {unpacked / 2**20:,.0f} MB, "
                                f"above the {MAX_PICKLED_BYTES >> 20} MB read whole here; refused unread (convert "
                                f"it to this project's .npz layout in parts)")
        for member in archive.namelist():
            key = member[:-4] if member.endswith(".npy") else member
            with archive.open(member) as fp:
                version = np.lib.format.read_magic(fp)
                read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
                    np.lib.format.read_array_header_2_0
                shape, fortran, dtype = read_header(fp)
                if not dtype.hasobject:
                    fp.close()
                    with archive.open(member) as fp2:
                        arrays[key] = np.lib.format.read_array(fp2, allow_pickle=False)
                    continue
                array = SafeUnpickler(fp).load()
            if not isinstance(array, np.ndarray) or array.shape != shape:
                raise ValueError(f"{key} does not unpickle to an array of shape {shape}")
            arrays[key] = array
    return arrays


def _load_baselines(path: str) -> dict:
    """OpenAI baselines HER demos: obs (E, T+1) of dicts, acs (E, T, |a|), info (E, T) of dicts.
    These are pickled object arrays, read with SafeUnpickler: plain values only, never code."""
    try:
        f = _read_npz_safely(path)
    except DemoFileError:
        raise
    except RefusedPickle as e:
        raise DemoFileError(f"demo file {path} holds a pickle that asks for {e}, which is not plain data; "
                            f"refused (nothing in it was run)") from None
    except Exception as e:
        raise DemoFileError(f"cannot read demo file {path}: {type(e).__name__}: {e}".splitlines()[0]) from None
    if not {"obs", "acs", "info"} <= set(f):
        raise DemoFileError(f"demo file {path} holds pickled objects but is not a baselines HER demo "
                            f"file (obs, acs, info)")
    obs, acs, info = f["obs"], f["acs"], f["info"]
    try:
        return {"obs": np.array([[s["observation"] for s in ep] for ep in obs], np.float32),
                "achieved_goal": np.array([[s["achieved_goal"] for s in ep] for ep in obs], np.float32),
                "desired_goal": np.array([[s["desired_goal"] for s in ep[:-1]] for ep in obs], np.float32),
                "actions": np.array(acs, np.float32),
                "success": np.array([bool(np.asarray(ep[-1]["is_success"]).item()) for ep in info]),
                "meta": np.array(json.dumps({"format": "openai-baselines-her"}))}
    except Exception as e:
        raise DemoFileError(f"demo file {path}: malformed baselines demo ({type(e).__name__}: {e})"
                            .splitlines()[0]) from None


def write_minari(dataset_id: str, parts, env_spec=None) -> str:
    """The demonstrations of `parts`, an iterable of (demos, rewards (E, T), is_success (E, T+1)) written as
    they come (one part in memory at a time), as the local Minari dataset `dataset_id`, in the directory
    Minari uses (MINARI_DATASETS_PATH, else ~/.minari/datasets). Rewards and is_success come from the env,
    which this module does not know. Returns the dataset's path."""
    import itertools
    import gymnasium as gym
    import minari
    from minari.data_collector import EpisodeBuffer
    path = new_minari_path(dataset_id)
    parts = iter(parts)
    first = next(parts)
    demos = first[0]
    box = lambda shape, low=-np.inf, high=np.inf: gym.spaces.Box(low, high, shape, np.float32)
    observation_space = gym.spaces.Dict({"observation": box(demos.o.shape[2:]), "achieved_goal": box(demos.g.shape[2:]),
                                         "desired_goal": box(demos.g.shape[2:])})

    def episodes():
        e = 0
        for part, rewards, is_success in itertools.chain([first], parts):
            check_minari_space(path, dataset_id, part)
            T = part.u.shape[1]
            goals = np.concatenate([part.g, part.g[:, -1:]], axis=1)      # T+1 rows, as Minari keeps observations
            for i in range(len(part.u)):
                yield EpisodeBuffer(
                    id=e, observations={"observation": part.o[i], "achieved_goal": part.ag[i], "desired_goal": goals[i]},
                    actions=part.u[i], rewards=list(rewards[i]), terminations=[False] * T,
                    truncations=[False] * (T - 1) + [True],
                    infos={"is_success": is_success[i].astype(bool), **{k: v[i] for k, v in (part.states or {}).items()}})
                e += 1
    namespace = os.path.dirname(path) if "/" in dataset_id else None
    new_namespace = namespace is not None and not os.path.exists(namespace)
    try:
        with warnings.catch_warnings():     # Minari asks for an author's name and email: not ours to invent
            warnings.simplefilter("ignore", UserWarning)
            dataset = minari.create_dataset_from_buffers(
                dataset_id, episodes(), env=env_spec, eval_env=env_spec, observation_space=observation_space,
                action_space=box(demos.u.shape[2:], -ACTION_LIMIT, ACTION_LIMIT),
                algorithm_name=demos.meta.get("demonstrator", "demonstrations"),
                code_permalink="demos.py of this project",
                description=f"demonstrations of {demos.meta.get('env_id', '?')} in oe.py's layout (simulator "
                            f"states {'in the infos' if demos.states else 'absent'})")
        dataset.storage.update_metadata({MINARI_META_KEY: json.dumps(demos.meta)})
    except Exception as e:      # nothing half-written may stay behind to block the name
        shutil.rmtree(path, ignore_errors=True)
        if new_namespace:
            shutil.rmtree(namespace, ignore_errors=True)
        if isinstance(e, DemoFileError):        # a part of the source that failed its checks while being written
            raise
        raise DemoFileError(f"cannot write the Minari dataset {dataset_id} at {path} ({type(e).__name__}: {e}); "
                            "nothing was left behind".splitlines()[0]) from None
    return path


# Minari's dataset ids, namespace/name-vN (the namespace optional), with nothing that could name a path
# outside the datasets directory: no '..', no leading '/', no spaces
MINARI_ID = re.compile(r"(?:[A-Za-z0-9_][A-Za-z0-9_-]*/)?[A-Za-z0-9_][A-Za-z0-9_-]*-v[0-9]+")


def checked_minari_id(dataset_id: str) -> str:
    if not MINARI_ID.fullmatch(dataset_id):
        raise DemoFileError(f"{dataset_id!r} is not a Minari dataset id: use namespace/name-vN (letters, digits, "
                            f"_ and -; for example oe/stack2-v0)")
    return dataset_id


def minari_path(dataset_id: str) -> str:
    """Where the Minari dataset `dataset_id` is, or will be: in MINARI_DATASETS_PATH, else ~/.minari/datasets,
    a folder Minari makes on first use (one that cannot be made, or is a file, is one line)."""
    from minari.storage import get_dataset_path
    checked_minari_id(dataset_id)
    try:
        return str(get_dataset_path(dataset_id))
    except OSError as e:
        folder = os.environ.get("MINARI_DATASETS_PATH", os.path.join("~", ".minari", "datasets"))
        why = "it is a file" if os.path.isfile(os.path.expanduser(folder)) else e.strerror or e
        raise DemoFileError(f"cannot use the Minari datasets folder {folder}: {why}") from None


def new_minari_path(dataset_id: str) -> str:
    """Where the Minari dataset `dataset_id` will be written; a one-line error if one is there already, or
    if its folder cannot be written."""
    path = minari_path(dataset_id)
    if os.path.exists(path):
        raise DemoFileError(f"a Minari dataset {dataset_id} exists already at {path}; choose another name "
                            f"(Minari never overwrites one)")
    folder = _nearest_folder(os.path.dirname(path))     # the namespace folder may not be there yet
    if not os.access(folder, os.W_OK):
        raise DemoFileError(f"cannot write the Minari dataset {dataset_id}: {folder} is read-only")
    return path


def _nearest_folder(path: str) -> str:
    """`path`, or its nearest ancestor that is a folder."""
    while not os.path.isdir(path):
        path = os.path.dirname(path)
    return path


MINARI_EPISODE_BYTES = 64 << 10   # HDF5's groups, attributes and chunk index of one episode, above its data
MINARI_SPACE_MARGIN = 64 << 20    # free space kept beyond the next part's estimate: HDF5 on a full disk can crash


def check_minari_space(path: str, dataset_id: str, demos: "Demos"):
    """Before a part of a dataset is written: room for it (twice its arrays, as HDF5 stores them, plus each
    episode's overhead) and a margin on the disk that holds `path`; else one line, before HDF5 fills it."""
    need = 2 * sum(a.nbytes for a in (demos.o, demos.ag, demos.g, demos.u, *(demos.states or {}).values())) + \
        len(demos.u) * MINARI_EPISODE_BYTES
    free = shutil.disk_usage(_nearest_folder(path)).free
    if free < need + MINARI_SPACE_MARGIN:
        raise DemoFileError(f"not enough free space for the Minari dataset {dataset_id} at {path}: its next "
                            f"{len(demos.u)} episodes need about {need / 2**20:,.0f} MB and a {MINARI_SPACE_MARGIN >> 20} "
                            f"MB margin, {free / 2**20:,.0f} MB are free; nothing was left behind")


MINARI_DATA_FILE = os.path.join("data", "main_data.hdf5")   # where Minari's hdf5 storage keeps the episodes
MINARI_MAX_ROW = 1 << 16         # numbers per step of one of an episode's arrays: far above any Fetch task's


def minari_episodes(dataset_id: str) -> int:
    """How many episodes the local Minari dataset holds, once its metadata agrees with its data: the
    episodes it declares are the episode groups its file holds (a count that Minari turns into an index
    array before reading anything, so a false one costs memory)."""
    import h5py
    path = minari_path(dataset_id)
    if not os.path.isfile(os.path.join(path, "data", "metadata.json")):
        raise DemoFileError(f"no local Minari dataset {dataset_id} (looked in {path}; "
                            f"`python demos.py --to-minari NAME` writes one)")
    with open(os.path.join(path, "data", "metadata.json")) as f:
        raw = json.load(f)
    # Minari makes the dataset's env (gym.make of its spec's entry point: code named by the file) when
    # the spaces are missing; a dataset must carry them, so that opening one never runs code.
    if not isinstance(raw, dict) or not {"observation_space", "action_space"} <= set(raw):
        raise DemoFileError(f"Minari dataset {dataset_id} does not record its observation and action spaces; "
                            f"refused (reading it would construct the env its metadata names)")
    if raw.get("data_format", "hdf5") != "hdf5" or not os.path.isfile(os.path.join(path, MINARI_DATA_FILE)):
        raise DemoFileError(f"Minari dataset {dataset_id} is not stored in Minari's hdf5 format, the one read here")
    with h5py.File(os.path.join(path, MINARI_DATA_FILE), "r") as f:
        held = len(f.keys())
    declared = raw.get("total_episodes")
    if declared != held:
        raise DemoFileError(f"Minari dataset {dataset_id}: its metadata declares {shown(declared)} episodes, its data "
                            f"holds {held}; refused")
    return held


def _check_minari_episodes(dataset_id: str, first: int, stop: int):
    """Each array of episodes first..stop-1, from the file's dataset headers before any is read: a step per
    row (at most one more than the episode's total_steps) of at most MINARI_MAX_ROW numbers."""
    import h5py
    with h5py.File(os.path.join(minari_path(dataset_id), MINARI_DATA_FILE), "r") as f:
        for e in range(first, stop):
            group = f.get(f"episode_{e}")
            steps = group.attrs.get("total_steps") if group is not None else None
            if not isinstance(steps, (int, np.integer)) or steps < 1:
                raise DemoFileError(f"Minari dataset {dataset_id}: episode {e} is missing or has no total_steps")
            arrays = []
            group.visititems(lambda name, item: arrays.append((name, item)) if isinstance(item, h5py.Dataset) else None)
            for name, item in arrays:
                if not item.shape or item.shape[0] > steps + 1 or int(np.prod(item.shape[1:])) > MINARI_MAX_ROW:
                    raise DemoFileError(f"Minari dataset {dataset_id}: episode {e}'s {name} has shape {item.shape}, "
                                        f"not one row per step of its {steps}")


def read_minari(dataset_id: str, first: int, stop: int) -> dict:
    """Episodes first..stop-1 of a local Minari dataset (minari_episodes checks it first) as the arrays of
    this file's layout (for _checked). Its episodes must be whole episodes of Dict observations
    (observation, achieved_goal, desired_goal), all of one length; success is infos["is_success"] at the
    last step (else a last reward of 0, the sparse convention); simulator states are taken from the infos
    when every one of STATE_KEYS is there."""
    import minari
    _check_minari_episodes(dataset_id, first, stop)
    dataset = minari.load_dataset(dataset_id, download=False)   # local only: nothing is fetched at run time
    raw = dataset.storage.metadata
    episodes = list(dataset.iterate_episodes(range(first, stop)))
    if not episodes:
        raise DemoFileError(f"Minari dataset {dataset_id} holds no episodes")
    lengths = sorted({len(ep) for ep in episodes})
    if len(lengths) > 1:
        raise DemoFileError(f"Minari dataset {dataset_id}: its episodes have {lengths[0]} to {lengths[-1]} steps; "
                            f"demonstrations must be whole episodes of one horizon")
    if not isinstance(episodes[0].observations, dict) or \
            not {"observation", "achieved_goal", "desired_goal"} <= set(episodes[0].observations):
        raise DemoFileError(f"Minari dataset {dataset_id}: its observations are not goal-env dicts "
                            f"(observation, achieved_goal, desired_goal)")
    stack = lambda get: np.stack([np.asarray(get(ep)) for ep in episodes])
    infos = episodes[0].infos or {}
    success = stack(lambda ep: ep.infos["is_success"][-1]) if "is_success" in infos else stack(lambda ep: ep.rewards[-1] == 0)
    raw_meta = dataset.storage.metadata.get(MINARI_META_KEY)
    env_id = json.loads(raw["env_spec"]).get("id") if isinstance(raw.get("env_spec"), str) else None
    meta = json.loads(raw_meta) if raw_meta else {"format": "minari", **({"env_id": env_id} if env_id else {})}
    data = {"obs": stack(lambda ep: ep.observations["observation"]),
            "achieved_goal": stack(lambda ep: ep.observations["achieved_goal"]),
            "desired_goal": stack(lambda ep: ep.observations["desired_goal"][:-1]),
            "actions": stack(lambda ep: ep.actions), "success": success.astype(bool).reshape(len(episodes)),
            "meta": np.array(json.dumps(meta))}
    if all(k in infos for k in STATE_KEYS):
        data.update({k: stack(lambda ep, k=k: ep.infos[k]) for k in STATE_KEYS})
    return data


def cache_path(gid: str, episodes: int) -> str:
    return os.path.join(CACHE_DIR, f"{gid}-{episodes}-seed{DEMO_SEED}.npz")


# == The simulator states a demonstration records, and a reset to one (oe.reset_to_demo_state, IV-D) ==

def get_sim_state(env: "gymnasium.Env") -> dict:
    """The simulator state a demonstration records at every step: joints and mocap pose."""
    d = env.unwrapped.data
    return {k: getattr(d, k).copy() for k in STATE_KEYS}


def sim_state_shapes(env: "gymnasium.Env") -> dict | None:
    """The shape of each part of get_sim_state's state in this env (None for an env without a simulator)."""
    return {k: v.shape for k, v in get_sim_state(env).items()} if hasattr(env.unwrapped, "data") else None


def set_sim_state(env: "gymnasium.Env", state: dict, goal: np.ndarray) -> dict:
    """Put the simulator in `state` with `goal` as the goal, and return the observation there."""
    import mujoco
    u = env.unwrapped
    for k in STATE_KEYS:
        getattr(u.data, k)[:] = state[k]
    u.goal = np.array(goal, dtype=np.float64)
    mujoco.mj_forward(u.model, u.data)
    return u._get_obs()
