"""The private names of the libraries the project builds on (a module or a name starting with
``_``: ``dagster._core``, sktime's ``_minirocket_multi_numba``, MLflow's
``_MLFLOW_IS_IN_SERVING_ENVIRONMENT``) are used in one place only, the module that owns each,
and that module's docstring says why; if an upgrade moves one, this test names it before a Dask
run, a rocket library or a served model fails."""

import ast
import importlib
import sys

from tests.conftest import PROJECT_DIR

LAYERS = ("motion", "resources", "reports", "assets_defs", "pipelines")
OWN = set(LAYERS)

# owner module -> the private names it imports; why is in the module's docstring, which names
# each of them
OWNED = {
    # dagster-dask's own executor loop turns Ctrl-C into a clean interruption with these two;
    # pipelines/dask_executor.py repeats that loop with its arguments wrapped for Dask
    "pipelines/dask_executor.py": {
        "dagster._core.errors": {"raise_execution_interrupts"},
        "dagster._utils": {"iterate_with_context"},
    },
    # MiniRocket's compiled kernels: fit, transform and the dilations of a stored transform,
    # without sktime's estimator (which cannot be rebuilt from plain arrays)
    "motion/models/rocket/minirocket.py": {
        "sktime.transformations.rocket._minirocket_multi_numba": {
            "_fit_multi",
            "_transform_multi",
            "_fit_dilations",
        },
    },
    # whether the model runs inside MLflow's scoring server (then the request deadline applies)
    "resources/served_library.py": {
        "mlflow.environment_variables": {"_MLFLOW_IS_IN_SERVING_ENVIRONMENT"},
    },
}


def _private(module: str, name: str = "") -> bool:
    return any(part.startswith("_") for part in module.split(".")) or name.startswith("_")


def private_imports() -> dict[str, dict[str, set[str]]]:
    """{module path: {library module: the private names imported from it}} over the layers."""
    found: dict[str, dict[str, set[str]]] = {}
    for layer in LAYERS:
        for path in sorted((PROJECT_DIR / layer).rglob("*.py")):
            where = str(path.relative_to(PROJECT_DIR))
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    top = node.module.split(".")[0]
                    if top in OWN or top in sys.stdlib_module_names:
                        continue
                    names = {a.name for a in node.names if _private(node.module, a.name)}
                    if names:
                        found.setdefault(where, {}).setdefault(node.module, set()).update(names)
                elif isinstance(node, ast.Import):
                    for alias in node.names:
                        top = alias.name.split(".")[0]
                        if top not in OWN | sys.stdlib_module_names and _private(alias.name):
                            found.setdefault(where, {})[alias.name] = set()
    return found


def test_private_library_names_are_imported_by_their_owner_only():
    assert private_imports() == OWNED


def test_each_owner_says_why_in_its_docstring():
    for owner, names in OWNED.items():
        docstring = ast.get_docstring(ast.parse((PROJECT_DIR / owner).read_text())) or ""
        for attributes in names.values():
            for attribute in attributes:
                assert attribute in docstring, f"{owner}'s docstring does not name {attribute}"


def test_every_owned_private_name_still_exists():
    for names in OWNED.values():
        for module, attributes in names.items():
            imported = importlib.import_module(module)
            for attribute in attributes:
                assert hasattr(imported, attribute), f"{module}.{attribute} moved"
