"""Dagster's private names (``dagster._...``) are used in one place only, the module that owns
each, and that module says why; if an upgrade moves one, this test names it before a Dask run
fails on a cluster."""

import ast
import importlib

from tests.conftest import PROJECT_DIR

# owner module -> the private names it imports, and why (also in the module's docstring)
OWNED = {
    # dagster-dask's own executor loop turns Ctrl-C into a clean interruption with these two;
    # pipelines/dask_executor.py repeats that loop with its arguments wrapped for Dask
    "pipelines/dask_executor.py": {
        "dagster._core.errors": {"raise_execution_interrupts"},
        "dagster._utils": {"iterate_with_context"},
    },
}


def private_imports() -> dict[str, dict[str, set[str]]]:
    found: dict[str, dict[str, set[str]]] = {}
    for layer in ("motion", "resources", "reports", "assets_defs", "pipelines"):
        for path in sorted((PROJECT_DIR / layer).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("dagster._"):
                    names = found.setdefault(str(path.relative_to(PROJECT_DIR)), {})
                    names.setdefault(node.module, set()).update(a.name for a in node.names)
                elif isinstance(node, ast.Import):
                    for alias in node.names:
                        if alias.name.startswith("dagster._"):
                            found.setdefault(str(path.relative_to(PROJECT_DIR)), {})[alias.name] = (
                                set()
                            )
    return found


def test_private_dagster_names_are_imported_by_their_owner_only():
    assert private_imports() == OWNED


def test_every_owned_private_name_still_exists():
    for names in OWNED.values():
        for module, attributes in names.items():
            imported = importlib.import_module(module)
            for attribute in attributes:
                assert hasattr(imported, attribute), f"{module}.{attribute} moved"
