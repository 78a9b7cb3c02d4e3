"""The README is the front door and docs/ the rooms behind it: every command they show is one
that exists (a make target, a module, a benchmark script, an installed tool), every page they
link to is there, and the README stays short enough to read in five minutes. The launcher lane
(tests/test_command_lines.py) runs `--help` of every module and script named here."""

import importlib.util
import re
import sys
from pathlib import Path

import pytest

from tests.conftest import PROJECT_DIR

PAGES = [PROJECT_DIR / "README.md"] + sorted(
    p
    for p in (PROJECT_DIR / "docs").glob("*.md")
    if p.name != "results.md"  # generated
)
README_MAX_LINES = 300


def code_of(page: Path) -> str:
    """The fenced blocks and inline code spans of a Markdown page, one per line."""
    text = page.read_text()
    fenced = re.findall(r"```[a-z]*\n(.*?)```", text, flags=re.S)
    prose = re.sub(r"```.*?```", "", text, flags=re.S)
    inline = re.findall(r"`([^`\n]+)`", prose)
    return "\n".join(fenced + inline)


def shown(pattern: str) -> set[str]:
    return {m for page in PAGES for m in re.findall(pattern, code_of(page))}


def make_targets() -> set[str]:
    makefile = (PROJECT_DIR / "Makefile").read_text()
    return set(re.findall(r"^([a-z][a-z-]*):", makefile, flags=re.M))


def modules_shown() -> set[str]:
    return shown(r"python -m ([a-z_][a-z0-9_.]*[a-z0-9_])")


def scripts_shown() -> set[str]:
    return shown(r"(benchmarks/[a-z_]+\.py)")


def test_every_make_target_shown_exists():
    named = shown(r"\bmake ([a-z][a-z-]*)")
    assert named >= {"run", "test"}  # the two commands
    assert named - make_targets() == set()


def test_every_module_and_script_shown_exists():
    assert modules_shown(), "no python -m command found: the extraction is broken"
    missing = [m for m in modules_shown() if importlib.util.find_spec(m) is None]
    missing += [s for s in scripts_shown() if not (PROJECT_DIR / s).is_file()]
    assert missing == []


def test_every_installed_tool_shown_is_installed():
    tools = shown(r"\.venv/bin/([a-z][a-z-]*)")
    assert {"python", "motion", "dagster", "mlflow"} <= tools
    binaries = Path(sys.executable).parent
    assert [t for t in tools if not (binaries / t).exists()] == []


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_linked_page_exists(page):
    links = re.findall(r"\]\(([^)#:]+)(?:#[^)]*)?\)", page.read_text())
    assert [link for link in links if not (page.parent / link).exists()] == []


def test_the_readme_is_a_front_door():
    lines = (PROJECT_DIR / "README.md").read_text().splitlines()
    assert len(lines) <= README_MAX_LINES
    headings = [line for line in lines if line.startswith("## ")]
    for section in ("The two commands", "Results", "The Dagster UI", "The CLI", "MLflow"):
        assert any(section in h for h in headings), section
    assert any("Bring your own recordings" in h for h in headings)


def test_the_checks_see_a_missing_target(tmp_path, monkeypatch):
    """The extraction finds a target that does not exist (so the checks above can fail)."""
    page = tmp_path / "page.md"
    page.write_text("Run `make no-such-target` or\n```bash\npython -m no.such.module\n```\n")
    monkeypatch.setattr("tests.test_docs.PAGES", [page])
    assert shown(r"\bmake ([a-z][a-z-]*)") - make_targets() == {"no-such-target"}
    assert modules_shown() == {"no.such.module"}


LAYERS = ("motion", "resources", "reports", "assets_defs", "pipelines")


def modules_not_in_the_map(text: str) -> list[str]:
    """The modules and subpackages of the layers that the map of docs/development.md
    ("Where things are": ``text``) does not name, as ``layer/name``."""
    missing = []
    for layer in LAYERS:
        # motion/'s rooms are mapped module by module; the other layers one level deep
        paths = (
            (PROJECT_DIR / layer).rglob("*")
            if layer == "motion"
            else (PROJECT_DIR / layer).iterdir()
        )
        for path in sorted(paths):
            if (
                path.name == "__init__.py"
                or "__pycache__" in path.parts
                or path.name.startswith("__")
            ):
                continue
            if path.suffix == ".py":
                shown = (f"`{path.name}`", f"`{path.stem}`", f"`{layer}/{path.name}`")
            elif path.is_dir() and (path / "__init__.py").exists():
                shown = (f"`{path.name}/`", f"`{layer}/{path.name}/`")
            else:
                continue
            if not any(name in text for name in shown):
                missing.append(path.relative_to(PROJECT_DIR).as_posix())
    return missing


def test_the_development_map_names_every_module():
    """docs/development.md's map of the code matches the tree: a module added, moved or
    renamed and not said there fails here (the test sees one left out: below)."""
    text = (PROJECT_DIR / "docs" / "development.md").read_text()
    where = text.split("## Where things are", 1)[1].split("\n## ", 1)[0]
    assert modules_not_in_the_map(where) == []
    assert modules_not_in_the_map(where.replace("`minirocket.py`", "")) == [
        "motion/models/rocket/minirocket.py"
    ]
