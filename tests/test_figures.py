"""The committed figures' tables are what their commands (results/figures.py) make from the committed curves."""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "results"))

import figures  # noqa: E402


def test_every_committed_summary_table_is_what_its_command_makes_from_the_committed_curves():
    assert figures.changed(tables_only=True) == []


def test_every_figure_in_the_list_is_committed_with_its_table():
    for figure in figures.FIGURES:
        for path in figures.outputs(figure):
            assert os.path.exists(os.path.join(figures.ROOT, path)), path
