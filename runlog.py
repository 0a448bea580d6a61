"""What a training run writes and reads beside the algorithm: checkpoints (atomic, versioned), the
TensorBoard log, progress.csv and its plot, and the one-line summaries. oe.py imports it; it imports
only plot_results and errors of ours."""
from __future__ import annotations

import contextlib
import csv
import dataclasses
import json
import math
import os
import warnings
import zipfile

import numpy as np
import torch

import plot_results
from errors import TrainingFault, UsageError


LOG_FIELDS = ("epoch", "env_steps", "optim_steps", "test_success", "test_success_target", "train_success",
              "critic_loss", "actor_loss", "q_pi", "bc_loss", "qfilter_accept", "q_demo", "q_pi_demo",
              "demo_reset_frac", "wall_s", "env_steps_per_s")
TIMING_FIELDS = ("wall_s", "env_steps_per_s")   # the only figures that differ between identical runs
DEMO_FIELDS = ("bc_loss", "qfilter_accept", "q_demo", "q_pi_demo")
CHECKPOINT = "checkpoint.pt"
CHECKPOINT_FORMAT = 1            # bumped whenever state_dict's layout changes; other versions are refused


def success_text(summary: dict) -> str:
    """'success 0.490 over 100 episodes, median steps to success 92.0' (summarise_episodes' figures);
    the median is 'none' when no episode succeeded."""
    median = summary["median_steps_to_success"]
    steps = "none" if math.isnan(median) else f"{median:.1f}"
    return f"success {summary['success']:.3f} over {summary['episodes']} episodes, median steps to success {steps}"


def summarise_episodes(success: np.ndarray, first_success: np.ndarray) -> dict:
    """Success rate over all episodes; median first-success step over the successful ones."""
    steps = first_success[np.asarray(success, bool)]
    return {"episodes": len(success), "success": float(np.mean(success)),
            "median_steps_to_success": float(np.median(steps)) if len(steps) else math.nan}


def _progress(it, desc: str, enabled: bool):
    """A progress bar over one epoch's cycles, only on a terminal: a redirected log gets the epoch lines
    alone, not the bar's carriage returns."""
    import sys
    if not (enabled and sys.stderr.isatty()):
        return it
    from tqdm import tqdm
    return tqdm(it, desc=desc, leave=False, dynamic_ncols=True)


def epoch_row(run, stats: list, episodes: list, test_success: tuple, seconds: float, new_steps: int) -> dict:
    """The epoch's row of progress.csv, appended to run.history: counters, test success (of the actor and
    of the target policy, NaN unless tested) and train success, the mean of every figure the updates
    reported (run.logged names them; the others are NaN), timing."""
    success = np.concatenate([e["success"] for e in episodes]).astype(np.float64)
    row = {"epoch": run.epoch, "env_steps": run.env_steps, "optim_steps": run.optim_steps,
           "test_success": test_success[0], "test_success_target": test_success[1],
           "train_success": float(np.mean(success)),
           "demo_reset_frac": float(np.mean(np.concatenate([e["from_demo"] for e in episodes])))}
    run.logged = [key for key in ("critic_loss", "actor_loss", "q_pi") + DEMO_FIELDS if key in stats[0]]
    for key in ("critic_loss", "actor_loss", "q_pi") + DEMO_FIELDS:
        row[key] = float(np.mean([s[key] for s in stats])) if key in stats[0] else math.nan
    row["wall_s"] = (run.history[-1]["wall_s"] if run.history else 0.0) + seconds
    row["env_steps_per_s"] = new_steps / seconds
    run.history.append(row)
    return row


def run_state(run, gather) -> dict:
    """A run's checkpoint: the shared state once, and every worker's own (its replay buffer and random
    generators, gathered to rank 0 by `gather`), so that a resume is exact for any worker count."""
    own = {"buffer": run.buffer.state_dict(), "rng": run.rng.bit_generator.state, "torch_rng": torch.get_rng_state(),
           "env_rngs": [e.unwrapped.np_random.bit_generator.state
                        for e in run.envs + run.eval_envs + run.target_test_envs]}
    return {"format": CHECKPOINT_FORMAT, "config": dataclasses.asdict(run.cfg), "env_id": run.env_id, "dims": run.dims,
            "epoch": run.epoch, "env_steps": run.env_steps, "optim_steps": run.optim_steps,
            "history": run.history, "agent": run.agent.state_dict(), "workers": gather(own)}


def load_run_state(run, d: dict):
    """Everything of a checkpoint back into run, exactly: the shared state, and this rank's own buffer
    and generators; a checkpoint whose parts do not fit the run is one UsageError."""
    try:
        restore_run_state(run, d)
    except (KeyError, IndexError, TypeError, ValueError, RuntimeError, AttributeError) as e:
        raise UsageError(f"the checkpoint does not fit this run ({type(e).__name__}: {e})") from None


def restore_run_state(run, d: dict):
    if d["dims"] != run.dims:
        raise UsageError(f"checkpoint dimensions {d['dims']} do not match env {run.cfg.env}: {run.dims}")
    missing = [k for k in run.agent.NETWORKS + run.agent.OPTIMISERS + NORMALISERS if k not in d["agent"]]
    if missing:     # a run may not go on with freshly initialised parts in the checkpoint's name
        raise UsageError(f"the checkpoint's agent lacks {', '.join(missing)}: not a whole run to continue")
    # checkpoints of single-process runs before per-worker state kept it at the top level
    workers = d.get("workers") or [{k: d[k] for k in ("buffer", "rng", "torch_rng", "env_rngs")}]
    if len(workers) != run.world:
        raise UsageError(f"the checkpoint was written by {len(workers)} worker(s); resume it with the same "
                         f"number (now {run.world}), e.g. torchrun --nproc_per_node={len(workers)}")
    run.epoch, run.env_steps, run.optim_steps, run.history = d["epoch"], d["env_steps"], d["optim_steps"], d["history"]
    run.agent.load_state_dict(d["agent"])
    own = workers[run.rank]
    run.buffer.load_state_dict(own["buffer"])
    run.rng.bit_generator.state = own["rng"]
    torch.set_rng_state(own["torch_rng"])
    for env, state in zip(run.envs + run.eval_envs + run.target_test_envs, own["env_rngs"]):
        env.unwrapped.np_random.bit_generator.state = state


def check_finite(run, row: dict):
    """Stop a diverged run before its checkpoint is written: every logged loss and Q, and every
    parameter of the four networks, must be finite."""
    for key in run.logged:
        if not math.isfinite(row[key]):
            raise TrainingFault(f"epoch {row['epoch']}: {key} is {row[key]}; the run stopped, "
                                f"{last_checkpoint_text(row['epoch'])}")
    for name in run.agent.NETWORKS:
        for pname, p in getattr(run.agent, name).named_parameters():
            if not torch.isfinite(p).all():
                raise TrainingFault(f"epoch {row['epoch']}: parameter {name}.{pname} is not finite; the run "
                                    f"stopped, {last_checkpoint_text(row['epoch'])}")


def last_checkpoint_text(epoch: int) -> str:
    """What is left after epoch `epoch` failed: the checkpoint of the epoch before, if there is one."""
    return f"its last checkpoint is that of epoch {epoch - 1}" if epoch > 1 else "no checkpoint was written"


def write_atomically(path: str, write, what: str, epoch: int | None = None):
    """write(tmp) then rename onto path, so that a kill or a failed write (disk full, a read-only or
    missing folder) never leaves half a file and the previous one stays as it was. A failure is one
    line naming the path, what failed and, during training, the epoch."""
    base, ext = os.path.splitext(path)
    tmp = f"{base}.tmp{ext}"            # the extension kept: writers that go by it (images, videos) still can
    try:
        write(tmp)
        os.replace(tmp, path)
    except Exception as e:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        reason = getattr(e, "strerror", None) or f"{type(e).__name__}: {e}"
        if epoch is None:
            raise UsageError(f"cannot write {what} {path}: {reason}") from None
        raise TrainingFault(f"epoch {epoch}: cannot write {what} {path} ({reason}); the run stopped, "
                            f"{last_checkpoint_text(epoch)}") from None


def check_writable(path: str, what: str):
    """Refuse, before any work, a file that could not be written: the nearest existing folder on its
    path must be a folder that takes a new file. Nothing is left behind (the probe file is removed, and
    the missing folders are made only when the file is written)."""
    folder = os.path.dirname(os.path.abspath(path))
    while not os.path.exists(folder):
        folder = os.path.dirname(folder)
    probe = os.path.join(folder, f".oe-write-probe-{os.getpid()}")
    try:
        if not os.path.isdir(folder):
            raise NotADirectoryError(20, f"{folder} is a file, not a folder")
        with open(probe, "wb"):
            pass
        os.remove(probe)
    except OSError as e:
        raise UsageError(f"cannot write the {what} {path}: {e.strerror or e}") from None


def save_checkpoint(state: dict, path: str):
    """Atomic (write_atomically): a failed write leaves the previous checkpoint loadable."""
    write_atomically(path, lambda tmp: torch.save(state, tmp), "checkpoint", epoch=state["epoch"])


def check_stored_archive(path: str, what: str):
    """torch.save writes an uncompressed zip archive, so a checkpoint unpacks to no more than its size on
    disk. A compressed member could unpack to any size (a few MB of deflated zeros to GB): refused from the
    zip directory alone, before anything is read."""
    if not zipfile.is_zipfile(path):
        raise UsageError(f"cannot read {what} {path}: not a zip archive as torch.save writes")
    with zipfile.ZipFile(path) as archive:
        members = archive.infolist()
    packed = [m.filename for m in members if m.compress_type != zipfile.ZIP_STORED]
    if packed:
        raise UsageError(f"{what} {path} holds compressed members ({packed[0]}), which torch.save never writes: "
                         f"refused unread, since they could unpack to any size")
    if sum(m.file_size for m in members) > os.path.getsize(path):
        raise UsageError(f"{what} {path} is malformed: its members claim more bytes than the file holds")


def load_checkpoint(path: str) -> dict:
    if os.path.isdir(path):
        path = os.path.join(path, CHECKPOINT)
    if not os.path.isfile(path):
        raise UsageError(f"no checkpoint at {path}")
    try:
        check_stored_archive(path, "checkpoint")
    except zipfile.BadZipFile as e:
        raise UsageError(f"cannot read checkpoint {path}: BadZipFile: {e}") from None
    try:
        with warnings.catch_warnings():     # torch's notes on a file's pickle protocol: it loads as data, or fails
            warnings.simplefilter("ignore", UserWarning)
            ckpt = torch.load(path, weights_only=True, map_location="cpu")   # any device's, onto any device
    except Exception as e:
        # the first sentence only: torch goes on to suggest weights_only=False, which would run the file's code
        reason = str(e).splitlines()[0].split(". ")[0] if str(e) else ""
        raise UsageError(f"cannot read checkpoint {path}: {type(e).__name__}: {reason}") from None
    version = ckpt.get("format", 1) if isinstance(ckpt, dict) else None    # format 1 was not yet stamped
    if version != CHECKPOINT_FORMAT:
        raise UsageError(f"checkpoint {path} has format {version!r}; this oe.py reads format {CHECKPOINT_FORMAT}")
    missing = [k for k in CHECKPOINT_KEYS if k not in ckpt]
    if missing:
        raise UsageError(f"checkpoint {path} lacks {', '.join(missing)}: not a whole checkpoint of oe.py")
    dims = ckpt["dims"]
    if not isinstance(dims, dict) or not all(isinstance(dims.get(k), int) and dims[k] >= 1 for k in DIMS_KEYS):
        raise UsageError(f"checkpoint {path} is malformed: its dims are not positive sizes of {', '.join(DIMS_KEYS)}")
    if not all(isinstance(ckpt[k], dict) for k in ("config", "agent")) or not isinstance(ckpt["epoch"], int):
        raise UsageError(f"checkpoint {path} is malformed: config and agent must be dicts, epoch a number")
    return ckpt


def tensorboard_writer(run):
    """TensorBoard event files in the run directory (`tensorboard --logdir runs`); progress.csv stays
    the record. A resumed run first drops events past its checkpoint, so no epoch is logged twice."""
    from torch.utils.tensorboard import SummaryWriter
    check_writable(os.path.join(run.cfg.run_dir, CHECKPOINT), "checkpoint")    # before the writer's thread starts:
    try:                                                                        # it would fail on its own too
        return SummaryWriter(run.cfg.run_dir, purge_step=run.env_steps + 1 if run.epoch else None)
    except OSError as e:
        raise TrainingFault(f"cannot write TensorBoard events in {run.cfg.run_dir} ({e.strerror or e})") from None


def log_tensorboard(writer, row: dict):
    """Every figure of the epoch's CSV row (but the epoch and step counters) against env steps."""
    try:
        for key in LOG_FIELDS[2:]:
            if math.isfinite(row[key]):
                writer.add_scalar(key, row[key], row["env_steps"])
        writer.flush()
    except OSError as e:
        raise TrainingFault(f"epoch {row['epoch']}: cannot write TensorBoard events ({e.strerror or e}); the run "
                            f"stopped, its checkpoint and progress.csv are those of epoch {row['epoch']}") from None


CHECKPOINT_KEYS = ("config", "env_id", "dims", "epoch", "env_steps", "optim_steps", "history", "agent")
POLICY_KIND = "policy"      # a checkpoint's "kind" when it holds only what acts (policy_state)
NORMALISERS = ("o_norm", "g_norm")


def policy_state(ckpt: dict, acting: tuple) -> dict:
    """What --play needs of a checkpoint and nothing more: the acting networks (theta and its target
    theta'), the normalisers, the config and the curve; no replay buffer, critic or optimiser state, so a
    few MB instead of hundreds. It loads through load_checkpoint, like the checkpoint it came from."""
    missing = [k for k in acting + NORMALISERS if k not in ckpt["agent"]]
    if missing:
        raise UsageError(f"the checkpoint holds no {', '.join(missing)}: there is no policy in it to keep")
    return {**{k: ckpt[k] for k in CHECKPOINT_KEYS}, "format": CHECKPOINT_FORMAT, "kind": POLICY_KIND,
            "agent": {k: ckpt["agent"][k] for k in acting + NORMALISERS}}


def is_policy(ckpt: dict) -> bool:
    return ckpt.get("kind") == POLICY_KIND
DIMS_KEYS = ("o", "g", "u", "T")


def duration_text(seconds: float) -> str:
    """'45s', '12m', '3h05m': as long as the figure needs, no longer."""
    minutes = round(seconds / 60)
    return f"{seconds:.0f}s" if seconds < 60 else f"{minutes}m" if minutes < 60 else f"{minutes // 60}h{minutes % 60:02d}m"


def epoch_summary(row: dict, epochs: int | None = None) -> str:
    """The epoch's line of the log; with epochs (the run's total), the whole run's estimated time left, at
    the mean pace of the epochs so far."""
    parts = [f"epoch {row['epoch']:3d}", f"steps {row['env_steps']:8d}", f"test {row['test_success']:.3f}",
             f"train {row['train_success']:.3f}"]
    if not math.isnan(row["test_success_target"]):
        parts.insert(3, f"target {row['test_success_target']:.3f}")
    for key, label, fmt in (("critic_loss", "Lq", ".4f"), ("q_pi", "Q", ".3f"), ("bc_loss", "Lbc", ".4f"),
                            ("qfilter_accept", "qfilter", ".2f")):
        if not math.isnan(row[key]):
            parts.append(f"{label} {row[key]:{fmt}}")
    if row["demo_reset_frac"] > 0:
        parts.append(f"demo-resets {row['demo_reset_frac']:.2f}")
    parts += [f"{row['env_steps_per_s']:.0f} steps/s", f"{row['wall_s']:.0f}s"]
    if epochs is not None and row["epoch"] < epochs:
        parts.append(f"~{duration_text(row['wall_s'] / row['epoch'] * (epochs - row['epoch']))} left")
    return "  ".join(parts)


def write_logs(run):
    """progress.csv (every logged figure, one row per epoch) and success.png (test success vs env steps, the
    target policy's too where it is tested), each written atomically (write_atomically): a failure stops
    the run in one line naming the file."""
    d, epoch = run.cfg.run_dir, run.epoch

    def csv_rows(tmp):
        with open(tmp, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=LOG_FIELDS)
            w.writeheader()
            w.writerows(run.history)
    write_atomically(os.path.join(d, "progress.csv"), csv_rows, "log", epoch)
    label = os.path.basename(os.path.normpath(d))     # runs/<env>-<method>-s<seed> unless --run-dir names it
    curves = {label: "test_success"}
    if run.cfg.test_target_policy:
        curves[label + ", target policy"] = "test_success_target"
    steps = np.array([row["env_steps"] for row in run.history])
    variants = {name: {run.cfg.seed: {"env_steps": steps, "test_success": np.array([row[k] for row in run.history])}}
                for name, k in curves.items()}
    write_atomically(os.path.join(d, "success.png"), lambda tmp: plot_results.plot(
        variants, tmp, f"{run.cfg.env} seed {run.cfg.seed}"), "plot", epoch)


def start_run_dir(run):
    """The run directory and its config.json (atomically), or one line saying why they cannot be written."""
    try:
        os.makedirs(run.cfg.run_dir, exist_ok=True)
    except OSError as e:
        raise UsageError(f"cannot create the run directory {run.cfg.run_dir}: {e.strerror or e}") from None

    def config(tmp):
        with open(tmp, "w") as f:
            json.dump({**dataclasses.asdict(run.cfg), "workers": run.world}, f, indent=2)
    write_atomically(os.path.join(run.cfg.run_dir, "config.json"), config, "config")
