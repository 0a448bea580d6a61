"""Does a policy trained on the give-ups demos give up too? Plays a checkpoint's test episodes (those of
`oe.py --play CKPT --seed 999`, the same success rate) and sorts its failures by how they end: standing still
with the gripper open (the demonstrator's give-up, demos.GIVE_UP), standing still with it closed, or still
moving. The same for the demonstrations themselves, from their file.

    python results/stack2_giveups/give_ups.py [CKPT ...] [--target-policy] [--test-episodes 200]
        [--demos demos/FetchStack2-v0-giveups.npz]

An episode stands still at the end when its gripper moves less than STILL_DISTANCE over its last STILL_STEPS
steps; its gripper is open there when the mean gripper action over those steps is positive (demos.OPEN)."""
import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
import cli  # noqa: E402
import errors  # noqa: E402
import oe  # noqa: E402

TEST_SEED = 999          # the plays' env seeds (`oe.py --play CKPT --seed 999`), none a run trained on
STILL_STEPS = 20         # the last steps of an episode looked at
STILL_DISTANCE = 0.01    # metres the gripper may move over them and still count as standing still
GRIP_POS = slice(0, 3)   # fetch_stack.py's observation starts with the gripper's position


def endings(grip_pos: np.ndarray, actions: np.ndarray, success: np.ndarray) -> dict:
    """Shares of episodes (rows of grip_pos: T+1 positions, actions: T actions) that succeed, and that fail
    standing still with the gripper open / closed, or fail still moving."""
    tail = grip_pos[:, -STILL_STEPS - 1:]
    still = np.linalg.norm(tail - tail[:, -1:], axis=-1).max(axis=1) < STILL_DISTANCE
    open_ = actions[:, -STILL_STEPS:, 3].mean(axis=1) > 0
    failed = ~success.astype(bool)
    return {"episodes": len(success), "success": float(success.mean()),
            "fail, still, open": float((failed & still & open_).mean()),
            "fail, still, closed": float((failed & still & ~open_).mean()),
            "fail, moving": float((failed & ~still).mean())}


def play_endings(path: str, n_episodes: int, target_policy: bool) -> dict:
    """The endings of n_episodes test episodes of a checkpoint's policy, as `oe.py --play` plays them."""
    ckpt = cli.checkpoint_for(path, {})
    cfg = oe.Config(**{**ckpt["config"], "demos": "none", "device": "cpu", "test_episodes": n_episodes,
                       "seed": TEST_SEED})
    run = oe.Run(cfg)
    cli.load_agent(run, ckpt, path, target_policy)
    episodes = cli.play_test_episodes(run.eval_envs, run.agent, run.dims, n_episodes, run.rng)
    return endings(episodes["observations"][:, :, GRIP_POS], episodes["actions"], episodes["success"])


def table(rows: dict) -> str:
    keys = ["episodes", "success", "fail, still, open", "fail, still, closed", "fail, moving"]
    lines = ["| episodes of | " + " | ".join(keys) + " |", "|---|" + "---:|" * len(keys)]
    lines += [f"| {name} | {r['episodes']} | " + " | ".join(f"{r[k]:.3f}" for k in keys[1:]) + " |"
              for name, r in rows.items()]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("checkpoints", nargs="*")
    p.add_argument("--target-policy", action="store_true", help="play each checkpoint's target policy")
    p.add_argument("--test-episodes", type=int, default=200)
    p.add_argument("--demos", default="demos/FetchStack2-v0-giveups.npz", help="a demo file to sort too ('' none)")
    args = p.parse_args(argv)
    rows = {}
    if args.demos:
        try:
            with np.load(args.demos) as d:
                rows[f"the demos ({args.demos})"] = endings(d["obs"][:, :, GRIP_POS], d["actions"], d["success"])
        except (OSError, KeyError, ValueError) as e:
            raise errors.UsageError(f"--demos {args.demos}: not a demo file ({e}); '' for none") from None
    for path in args.checkpoints:
        name = f"{path}{' (target policy)' if args.target_policy else ''}"
        rows[name] = play_endings(path, args.test_episodes, args.target_policy)
        print(f"{name}: {rows[name]}", file=sys.stderr, flush=True)
    print(table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(cli.cli(main))
