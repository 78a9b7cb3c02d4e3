"""Every ``from <project module> import name`` in the project resolves: after a module is split
or a name moves, a benchmark or a test that still imports it from the old place fails here,
not when someone next runs it."""

import ast
import importlib

from tests.conftest import PROJECT_DIR

PACKAGES = ("motion", "resources", "reports", "assets_defs", "pipelines")
FOLDERS = (*PACKAGES, "benchmarks", "tests")


def unresolved(root=PROJECT_DIR) -> list[str]:
    problems = []
    for folder in FOLDERS:
        for path in sorted((root / folder).rglob("*.py")):
            tree = ast.parse(path.read_text(), filename=str(path))
            for node in ast.walk(tree):
                if not isinstance(node, ast.ImportFrom) or node.level or not node.module:
                    continue
                if node.module.split(".")[0] not in PACKAGES:
                    continue
                where = f"{path.relative_to(root)}:{node.lineno}"
                try:
                    module = importlib.import_module(node.module)
                except ImportError as error:
                    problems.append(f"{where}: {node.module}: {error}")
                    continue
                for alias in node.names:
                    if hasattr(module, alias.name):
                        continue
                    try:  # a submodule: from motion.models import dmp
                        importlib.import_module(f"{node.module}.{alias.name}")
                    except ImportError:
                        problems.append(f"{where}: {node.module} has no {alias.name}")
    return problems


def test_every_project_import_resolves(monkeypatch, tmp_path):
    monkeypatch.setenv("DAGSTER_HOME", str(tmp_path))  # pipelines.definitions reads it
    assert unresolved() == []


def test_the_check_sees_a_name_that_moved(tmp_path):
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "benchmarks" / "old.py").write_text(
        "from motion.models.hmm.gaussian_hmm import hmm_distances\n"
    )
    assert unresolved(tmp_path) == [
        "benchmarks/old.py:1: motion.models.hmm.gaussian_hmm has no hmm_distances"
    ]


def test_the_files_scheduled_first_exist():
    """tests/conftest.py's SLOWEST_FILES name test files: a renamed one would silently lose
    its place at the front of `make test`'s queue."""
    from tests.conftest import SLOWEST_FILES

    assert [name for name in SLOWEST_FILES if not (PROJECT_DIR / name).is_file()] == []
