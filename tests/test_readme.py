"""The README quotes the generated report, never numbers typed by hand: its results table is
the `Summary` table of docs/results.md, as `make run` last wrote it."""

from tests.conftest import PROJECT_DIR

START, END = "<!-- summary from docs/results.md -->", "<!-- end of summary -->"


def summary_table(markdown: str) -> str:
    """The first Markdown table after the heading ``## Summary``."""
    after = markdown.split("## Summary", 1)[1]
    block = []
    for line in after.splitlines():
        if line.startswith("|"):
            block.append(line)
        elif block:
            break
    assert block, "no table under ## Summary"
    return "\n".join(block)


def test_readme_quotes_the_generated_summary():
    readme = (PROJECT_DIR / "README.md").read_text()
    report = (PROJECT_DIR / "docs" / "results.md").read_text()
    assert START in readme and END in readme
    quoted = readme.split(START, 1)[1].split(END, 1)[0].strip()
    assert quoted == summary_table(report), "copy the Summary table of docs/results.md"


def python_examples(markdown: str) -> list[str]:
    """The ```python blocks of a Markdown text."""
    return [block.split("```", 1)[0] for block in markdown.split("```python\n")[1:]]


def test_the_readme_python_example_runs(blocks, tmp_path, monkeypatch):
    """The README's Python example, run as it stands (issue 38), in a folder holding what it
    names: a blocks DMP library in libraries/ and a new recording in new/."""
    import numpy as np

    from motion.data import blocks as blocks_generator
    from motion.data.writing import write_dataset
    from motion.library import library_from_dataset, save_library

    (example,) = python_examples((PROJECT_DIR / "README.md").read_text())
    save_library(library_from_dataset(blocks, "dmp"), tmp_path / "libraries" / "blocks-dmp.json")
    recordings, labels = blocks_generator.generate(21)
    write_dataset(tmp_path / "new_set", recordings[:1], labels[:1])
    (tmp_path / "new").mkdir()
    first = sorted((tmp_path / "new_set" / "recordings").glob("*.csv"))[0]
    (tmp_path / "new" / "rec01.csv").write_text(first.read_text())
    monkeypatch.chdir(tmp_path)
    names: dict = {}
    exec(compile(example, "README.md", "exec"), names)
    np.testing.assert_allclose(names["positions"][-1], [0.05, 0.075], atol=0.01)  # the goal
    assert abs(names["times"][-1] - 2.0) < 0.05  # the duration
    assert len(names["table"]) >= 1 and names["table"]["cluster"].notna().all()
