"""Execute the notebooks and store them with their outputs, so that they show their figures when opened
without running them (on GitHub, or in Jupyter):

    python notebooks/run.py                     # all three, in place (a few minutes on 2 cores)
    python notebooks/run.py notebooks/01_her_bitflip.ipynb

Each runs top to bottom in a fresh kernel in its own folder, as `pytest` (nbmake) runs it; a
notebook whose cell fails is left as it was and the command exits 1, naming the cell.
"""
from __future__ import annotations

import glob
import os
import sys

import nbformat
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError

HERE = os.path.dirname(os.path.abspath(__file__))
CELL_TIMEOUT_S = 900        # as pytest.ini's --nbmake-timeout


def execute(path: str) -> None:
    """Run the notebook at path in a fresh kernel, in its own folder, and write it back with its outputs
    (atomically: a failure leaves the stored notebook untouched)."""
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=CELL_TIMEOUT_S, kernel_name="python3",
                   resources={"metadata": {"path": os.path.dirname(os.path.abspath(path))}}).execute()
    tmp = path + ".tmp"
    nbformat.write(nb, tmp)
    os.replace(tmp, path)


def main(paths: list[str]) -> int:
    for path in paths or sorted(glob.glob(os.path.join(HERE, "*.ipynb"))):
        try:
            execute(path)
        except CellExecutionError as e:
            print(f"error: {path}: a cell failed: {e.ename}: {e.evalue}", file=sys.stderr)
            return 1
        print(f"{path}: executed, stored with its outputs")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
