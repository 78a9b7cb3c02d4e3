"""The layers import downwards only (../shared/DESIGN.md, "Rules of the house"): pipelines/ ->
assets_defs/ -> reports/ -> resources/ -> motion/; motion/ imports neither Dagster nor MLflow
nor the layers above it. An ast check of every import statement (module level and inside
functions)."""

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


# Inside motion/, the rooms bottom to top (issue 51); rooms on one level import neither each
# other nor anything above. The data-set loader (motion.models.datasets) sits with the models
# because it checks [defaults.<model>] against their registry, and the importers above them
# because they check what they write with that loader.
MOTION_LEVELS = [
    ["settings"],
    ["data"],
    ["similarity"],
    ["models", "ap"],
    ["importers", "baselines"],
    ["research"],
    ["library"],
    ["kernels"],  # compiles every kernel by calling their callers (make install)
]


def motion_room(module: str) -> str | None:
    """``motion.ap.sweep`` -> ``ap``; None for a module outside motion/ or motion itself."""
    parts = module.split(".")
    return parts[1] if parts[0] == "motion" and len(parts) > 1 else None


def motion_violations(root: Path = PROJECT_DIR) -> list[str]:
    level = {room: i for i, rooms in enumerate(MOTION_LEVELS) for room in rooms}
    problems = []
    for path in sorted((root / "motion").rglob("*.py")):
        parts = path.relative_to(root).with_suffix("").parts
        own = parts[1] if len(parts) > 1 and parts[1] != "__init__" else None
        if own is None:
            continue
        for line, module in imported_modules(path):
            room = motion_room(module)
            if room is None or room == own:
                continue
            if room not in level or own not in level or level[room] >= level[own]:
                problems.append(f"{path.relative_to(root)}:{line} ({own}) imports {module}")
    return problems


def test_the_rooms_of_motion_import_downwards_only():
    assert motion_violations() == []


def test_every_room_of_motion_has_its_level():
    rooms = {p.name for p in (PROJECT_DIR / "motion").iterdir() if (p / "__init__.py").exists()}
    rooms |= {p.stem for p in (PROJECT_DIR / "motion").glob("*.py") if p.stem != "__init__"}
    assert rooms == {room for rooms in MOTION_LEVELS for room in rooms}


def test_the_room_check_sees_an_upward_and_a_sideways_import(tmp_path):
    for room in ("data", "models", "ap"):
        (tmp_path / "motion" / room).mkdir(parents=True)
    (tmp_path / "motion" / "data" / "capture.py").write_text(
        "def f():\n    from motion.models import MODEL_IDS\n"
    )
    (tmp_path / "motion" / "ap" / "sweep.py").write_text("import motion.models.dmp.primitive\n")
    (tmp_path / "motion" / "models" / "fit.py").write_text("from motion.data import capture\n")
    assert motion_violations(tmp_path) == [
        "motion/ap/sweep.py:1 (ap) imports motion.models.dmp.primitive",
        "motion/data/capture.py:2 (data) imports motion.models",
    ]


def test_the_check_sees_an_upward_import(tmp_path, monkeypatch):
    """The check fails when an asset module imports the wiring layer."""
    fake = tmp_path / "assets_defs"
    fake.mkdir()
    (fake / "bad.py").write_text("def f():\n    from pipelines.definitions import ASSETS\n")
    monkeypatch.setattr("tests.test_layers.PROJECT_DIR", tmp_path)
    assert violations("assets_defs") == ["assets_defs/bad.py:2 imports pipelines.definitions"]


def top_level_imports(path: Path) -> set[str]:
    """The modules a file imports when it is imported (statements outside functions and
    classes), resolved to project modules where ``from x import y`` names a submodule."""
    tree = ast.parse(path.read_text(), filename=str(path))
    found: set[str] = set()

    def visit(nodes):
        for node in nodes:
            if isinstance(node, ast.Import):
                found.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found.add(node.module)
                found.update(f"{node.module}.{alias.name}" for alias in node.names)
            elif isinstance(node, ast.If | ast.Try | ast.With):
                visit(getattr(node, "body", []) + getattr(node, "orelse", []))
                for handler in getattr(node, "handlers", []):
                    visit(handler.body)

    visit(tree.body)
    return found


def every_import(path: Path) -> set[str]:
    """The modules a file imports anywhere, inside functions too (what it imports when they
    run), resolved to project modules where ``from x import y`` names a submodule."""
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.add(node.module)
            found.update(f"{node.module}.{alias.name}" for alias in node.names)
    return found


def module_graph(root: Path, imports=top_level_imports) -> dict[str, set[str]]:
    modules = {}
    for layer in LAYERS:
        for path in sorted((root / layer).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            modules[name] = path
    return {name: imports(path) & set(modules) - {name} for name, path in modules.items()}


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    cycles, state = [], {}

    def visit(module, stack):
        state[module] = "open"
        for target in sorted(graph[module]):
            if state.get(target) == "open":
                cycles.append(stack[stack.index(target) :] + [target])
            elif target not in state:
                visit(target, stack + [target])
        state[module] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    return cycles


def test_no_module_imports_itself_round_a_circle():
    """Module-level imports form no circle (the circle capture <-> definitions is gone)."""
    assert import_cycles(module_graph(PROJECT_DIR)) == []


def test_no_import_inside_a_function_hides_a_circle():
    """Nor do imports inside functions (issue 38): a registry that imports its entries in a
    function while they import it back, or a bottom module that imports the registry lazily,
    is a circle that only works by the order things happen to load in."""
    assert import_cycles(module_graph(PROJECT_DIR, every_import)) == []


def test_the_cycle_check_sees_a_circle_through_a_function(tmp_path):
    (tmp_path / "motion" / "models").mkdir(parents=True)
    (tmp_path / "motion" / "models" / "__init__.py").write_text(
        "def _registry():\n    from motion.models import dmp\n\n\nMODELS = _registry()\n"
    )
    (tmp_path / "motion" / "models" / "dmp.py").write_text("from motion.models import Base\n")
    assert import_cycles(module_graph(tmp_path)) == []  # invisible at module level
    assert import_cycles(module_graph(tmp_path, every_import)) == [
        ["motion.models", "motion.models.dmp", "motion.models"]
    ]


def test_the_cycle_check_sees_a_circle(tmp_path):
    (tmp_path / "assets_defs").mkdir()
    (tmp_path / "assets_defs" / "a.py").write_text("from assets_defs import b\n")
    (tmp_path / "assets_defs" / "b.py").write_text("import assets_defs.a\n")
    assert import_cycles(module_graph(tmp_path)) == [
        ["assets_defs.a", "assets_defs.b", "assets_defs.a"]
    ]
