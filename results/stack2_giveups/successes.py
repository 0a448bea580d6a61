"""The give-ups demo file cut to its successful demonstrations: what a perfect filter of whole episodes
would leave (BC alone on it is the reference a Q-filter that dropped every failed demo would reach).

    python results/stack2_giveups/successes.py demos/FetchStack2-v0-giveups.npz demos/FetchStack2-v0-giveups-successes.npz
"""
import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
import cli  # noqa: E402
import demo_file  # noqa: E402
import errors  # noqa: E402
import oe  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("source")
    p.add_argument("out")
    args = p.parse_args(argv)
    source, out = args.source, args.out
    if os.path.exists(out):
        raise errors.UsageError(f"{out} exists; not overwritten")
    try:
        with np.load(source) as d:
            meta = json.loads(str(d["meta"]))
            keep = d["success"].astype(bool)
            arrays = {k: d[k][keep] for k in d.files if k != "meta"}
    except (OSError, KeyError, ValueError) as e:
        raise errors.UsageError(f"{source} is not a demo file: {e}") from None
    if not keep.any():
        raise errors.UsageError(f"{source} has no successful episode")
    meta.update(attempts=int(keep.sum()), demonstrator_success_rate=1.0,
                subset_of=f"{os.path.basename(source)}: its {int(keep.sum())} successful episodes of {len(keep)}")
    demo_file.save(out, arrays, meta)
    print(f"{out}: {int(keep.sum())} of {len(keep)} episodes ({source}'s successful ones)")
    return 0


if __name__ == "__main__":
    sys.exit(cli.cli(main))
