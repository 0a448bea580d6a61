"""The project's imports run one way: the envs (bitflip, fetch_stack) and leaf modules import none of ours,
runlog.py and envs.py only those, oe.py only all of these, and everything else imports oe (the command-line
entry points aside)."""
import ast
import os

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OURS = {os.path.splitext(f)[0] for f in os.listdir(ROOT) if f.endswith(".py")}
LEAVES = {"bitflip", "fetch_stack", "distributed", "demo_file", "plot_results", "hardware", "errors", "recipes"}
BESIDE = {"runlog", "envs"}     # the run's files, and the envs by name, beside oe.py: they import only leaves


def imports_of(module: str) -> set:
    """Our modules that `module` imports anywhere, except under `if __name__ == "__main__":`."""
    tree = ast.parse(open(os.path.join(ROOT, module + ".py")).read())
    found = set()

    def visit(node):
        if isinstance(node, ast.If) and "__main__" in ast.unparse(node.test):
            return                                  # the entry point may start the command line
        if isinstance(node, ast.Import):
            found.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module.split(".")[0])
        for child in ast.iter_child_nodes(node):
            visit(child)
    visit(tree)
    return found & OURS - {module}


def test_the_envs_and_leaf_modules_import_none_of_ours():
    for leaf in LEAVES:
        assert imports_of(leaf) == set(), leaf


def test_oe_imports_only_the_envs_the_leaf_modules_and_its_run_files():
    assert imports_of("oe") <= LEAVES | BESIDE
    for module in BESIDE:
        assert imports_of(module) <= LEAVES, module


def test_the_import_graph_has_no_cycle():
    graph = {m: imports_of(m) for m in OURS}
    done, stack = set(), []

    def walk(m):
        assert m not in stack, "import cycle: " + " -> ".join(stack[stack.index(m):] + [m])
        if m in done:
            return
        stack.append(m)
        for n in graph[m]:
            walk(n)
        stack.pop()
        done.add(m)
    for m in graph:
        walk(m)


def test_every_envs_scripted_demonstrator_is_where_demos_auto_looks():
    import demo_file
    import demos
    assert set(demos.DEMONSTRATORS) == set(demo_file.SCRIPTED_DEMO_ENVS)


def test_python_oe_py_runs_the_file_once():
    """`python oe.py` starts the command line, which imports `oe`: that must be this very module, not a
    second execution of the file (whose classes would differ from those the first defined)."""
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-X", "importtime", os.path.join(ROOT, "oe.py"), "--help"],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0
    imported = [line.rsplit("|", 1)[-1].strip() for line in out.stderr.splitlines() if "|" in line]
    assert "cli" in imported and "oe" not in imported


def test_oe_py_reads_like_the_paper_short_functions_and_every_beyond_the_paper_setting_in_one_block():
    import dataclasses
    import oe
    tree = ast.parse(open(os.path.join(ROOT, "oe.py")).read())
    lengths = {n.name: n.end_lineno - n.lineno + 1 for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
    assert max(lengths.values()) <= 35, {k: v for k, v in lengths.items() if v > 35}
    update = next(n for n in ast.walk(tree) if isinstance(n, ast.ClassDef) and n.name == "Agent").body
    assert next(f for f in update if getattr(f, "name", "") == "update").end_lineno - \
        next(f for f in update if getattr(f, "name", "") == "update").lineno + 1 <= 30
    beyond = [f.metadata.get("beyond", False) for f in dataclasses.fields(oe.Config)]
    assert beyond.index(True) + beyond.count(True) == len(beyond), "the beyond-the-paper fields end Config"
    assert all(f.metadata["help"].startswith("beyond the paper: ") == f.metadata.get("beyond", False)
               for f in dataclasses.fields(oe.Config))
