"""The notebooks are stored with their outputs (so they show their figures unopened), and the one command
that regenerates them, `python notebooks/run.py`, executes a notebook in place or leaves it untouched."""
import glob
import os
import sys

import nbformat

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "notebooks"))
import run as notebooks_run  # noqa: E402


def test_every_stored_notebook_has_the_outputs_of_every_code_cell_and_a_figure():
    paths = sorted(glob.glob(os.path.join(ROOT, "notebooks", "*.ipynb")))
    assert len(paths) == 3
    for path in paths:
        code = [c for c in nbformat.read(path, as_version=4).cells if c.cell_type == "code"]
        assert all(c.execution_count for c in code), f"{path}: regenerate with python notebooks/run.py"
        assert any(o.get("data", {}).get("image/png") for c in code for o in c.outputs), path


def notebook(path, source):
    nb = nbformat.v4.new_notebook(cells=[nbformat.v4.new_code_cell(source)])
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nbformat.write(nb, str(path))


def test_run_py_executes_a_notebook_in_place_and_leaves_a_failing_one_untouched(tmp_path, capsys):
    good, bad = tmp_path / "good.ipynb", tmp_path / "bad.ipynb"
    notebook(good, "print(6 * 7)")
    notebook(bad, "raise ValueError('no')")
    before = bad.read_text()
    assert notebooks_run.main([str(good)]) == 0
    assert nbformat.read(str(good), as_version=4).cells[0].outputs[0]["text"] == "42\n"
    assert notebooks_run.main([str(bad)]) == 1
    assert bad.read_text() == before and "ValueError: no" in capsys.readouterr().err
