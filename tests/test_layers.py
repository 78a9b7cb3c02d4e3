"""The layers import downwards only (DESIGN.md): pipelines/ -> assets_defs/ -> reports/ ->
resources/ -> motion/; motion/ imports neither Dagster nor MLflow nor the layers above it. An
ast check of every import statement (module level and inside functions)."""

import ast
from pathlib import Path

import pytest

from tests.conftest import PROJECT_DIR

LAYERS = ["motion", "resources", "reports", "assets_defs", "pipelines"]  # bottom to top


def imported_modules(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
    return found


def violations(layer: str) -> list[str]:
    above = LAYERS[LAYERS.index(layer) + 1 :]
    forbidden = set(above) | ({"dagster", "mlflow"} if layer == "motion" else set())
    problems = []
    for path in sorted((PROJECT_DIR / layer).rglob("*.py")):
        for line, module in imported_modules(path):
            if module.split(".")[0] in forbidden:
                problems.append(f"{path.relative_to(PROJECT_DIR)}:{line} imports {module}")
    return problems


@pytest.mark.parametrize("layer", LAYERS[:-1])
def test_a_layer_imports_no_layer_above_it(layer):
    assert violations(layer) == []


def test_the_check_sees_an_upward_import(tmp_path, monkeypatch):
    """The check fails when an asset module imports the wiring layer."""
    fake = tmp_path / "assets_defs"
    fake.mkdir()
    (fake / "bad.py").write_text("def f():\n    from pipelines.definitions import ASSETS\n")
    monkeypatch.setattr("tests.test_layers.PROJECT_DIR", tmp_path)
    assert violations("assets_defs") == ["assets_defs/bad.py:2 imports pipelines.definitions"]
