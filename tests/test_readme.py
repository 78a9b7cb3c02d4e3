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
