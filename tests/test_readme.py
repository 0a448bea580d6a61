"""The README's equation-to-code map names functions that exist, at their current lines."""
import inspect
import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

import oe  # noqa: E402


def equation_map():
    text = open(os.path.join(ROOT, "README.md")).read()
    table = text.split("<!-- equation-map -->")[1].split("<!-- /equation-map -->")[0]
    return re.findall(r"\| `([\w.]+)` \| (\d+)–(\d+) \|", table)


def test_every_function_in_the_equation_map_exists_at_the_lines_given():
    rows = equation_map()
    assert len(rows) >= 15
    stale = []
    for name, start, end in rows:
        obj = oe
        for part in name.split("."):
            assert hasattr(obj, part), f"README names oe.{name}, which does not exist"
            obj = getattr(obj, part)
        src, first = inspect.getsourcelines(obj)
        if (int(start), int(end)) != (first, first + len(src) - 1):
            stale.append(f"{name}: README says {start}–{end}, oe.py has {first}–{first + len(src) - 1}")
    assert not stale, "update the README's equation map: " + "; ".join(stale)


def test_the_quick_start_is_the_install_and_test_command_that_ci_runs():
    readme = open(os.path.join(ROOT, "README.md")).read()
    ci = open(os.path.join(ROOT, ".ci", "run")).read()
    assert "pip install -r requirements.txt && python oe.py" in readme
    assert "pip install -r requirements.txt" in ci and "\npytest" in ci


def between(text: str, marker: str) -> str:
    return text.split(f"<!-- {marker} -->\n")[1].split(f"<!-- /{marker} -->")[0].strip()


def test_the_claims_tables_are_the_ones_results_claims_py_makes_from_the_committed_curves():
    sys.path.insert(0, os.path.join(ROOT, "results"))
    import claims
    readme = open(os.path.join(ROOT, "README.md")).read()
    assert between(readme, "claims-table") == claims.summary(), "refresh it: python results/claims.py --summary"
    results = open(os.path.join(ROOT, "results", "README.md")).read()
    assert between(results, "results-table") == claims.table(), "refresh results/README.md's: python results/claims.py"
    assert len(claims.SUMMARY) <= 11


def test_the_recipes_table_is_the_one_recipes_py_makes():
    import recipes
    readme = open(os.path.join(ROOT, "README.md")).read()
    assert between(readme, "recipes-table") == recipes.table()


def test_the_readme_is_read_in_ten_minutes_and_names_no_machine_of_ours():
    readme = open(os.path.join(ROOT, "README.md")).read()
    assert readme.count("\n") <= 200
    pages = [os.path.join(ROOT, "README.md")] + [os.path.join(folder, f) for sub in ("docs", "notebooks", "results")
                                                   for folder, _, files in os.walk(os.path.join(ROOT, sub)) for f in files
                                                   if f.endswith((".md", ".ipynb"))]
    found = [(os.path.relpath(p, ROOT), m.group()) for p in pages
             for m in re.finditer(r"~/oe-|OE_RUNS|OE_COMMIT|in progress|/root/|/work/|/tmp/oe-|[Ii]ssues? \d+|[Ss]essions? \d+",
                                  open(p).read())]
    assert not found, found


def test_a_claims_spec_ending_target_policy_reads_the_target_policys_curves():
    sys.path.insert(0, os.path.join(ROOT, "results"))
    import claims
    spec = "stack2_confirm/margin1-lra3e-4-wd0.1"
    actor, target = claims.runs(spec), claims.runs(spec + claims.TARGET_POLICY)
    assert actor.keys() == target.keys()
    for seed in actor:
        assert (target[seed]["test_success"] == actor[seed]["test_success_target"]).all()
        assert not (target[seed]["test_success"] == actor[seed]["test_success"]).all()


def test_a_claim_leaves_out_the_seeds_still_in_flight(tmp_path, monkeypatch):
    sys.path.insert(0, os.path.join(ROOT, "results"))
    import claims
    variant = tmp_path / "group" / "oe"
    variant.mkdir(parents=True)
    for seed, wall in ((0, "wall:    4000 s"), (1, "wall:    IN FLIGHT since 2026-12-17T22:05:00Z, 60 s so far")):
        (variant / f"seed{seed}.csv").write_text("env_steps,test_success,wall_s\n10000,0.5,60\n")
        (variant / f"seed{seed}.txt").write_text(f"command: python oe.py --seed {seed}\n{wall}\n")
    monkeypatch.setattr(claims, "HERE", str(tmp_path))
    assert list(claims.runs("group/oe")) == ["0"]


def test_a_claim_with_a_budget_cuts_every_curve_there_and_counts_a_seed_in_flight_past_it(tmp_path, monkeypatch):
    sys.path.insert(0, os.path.join(ROOT, "results"))
    import claims
    variant = tmp_path / "group" / "oe"
    variant.mkdir(parents=True)
    curve = "env_steps,test_success,wall_s\n10000,0.5,60\n20000,0.9,120\n"
    for seed, wall in ((0, "wall:    4000 s"), (1, "wall:    IN FLIGHT since 2026-12-17T22:05:00Z, 60 s so far")):
        (variant / f"seed{seed}.csv").write_text(curve)
        (variant / f"seed{seed}.txt").write_text(f"command: python oe.py --seed {seed}\n{wall}\n")
    monkeypatch.setattr(claims, "HERE", str(tmp_path))
    cut = claims.runs("group/oe", budget=10000)
    assert list(cut) == ["0", "1"]
    assert all(r["test_success"].tolist() == [0.5] for r in cut.values())
    assert list(claims.runs("group/oe", budget=30000)) == ["0"]


def test_every_relative_link_of_the_readme_and_its_pages_names_a_file_that_exists():
    broken = []
    for page in ("README.md", "docs/usage.md", "docs/speed.md", "docs/fetch_stack.md", "results/README.md"):
        text = open(os.path.join(ROOT, page)).read()
        for target in re.findall(r"\]\(([^)#\s]+)", text):
            if not target.startswith("http") and not os.path.exists(
                    os.path.join(ROOT, os.path.dirname(page), target)):
                broken.append(f"{page}: {target}")
    assert not broken, broken


def rewrite_line_ranges():
    """`python tests/test_readme.py`: bring the README's line ranges up to date with oe.py."""
    path = os.path.join(ROOT, "README.md")
    text = open(path).read()
    for name, start, end in equation_map():
        obj = oe
        for part in name.split("."):
            obj = getattr(obj, part)
        src, first = inspect.getsourcelines(obj)
        text = text.replace(f"| `{name}` | {start}–{end} |", f"| `{name}` | {first}–{first + len(src) - 1} |")
    open(path, "w").write(text)


if __name__ == "__main__":
    rewrite_line_ranges()
