"""Every `python -m` entry point answers --help without side effects and refuses unknown
options (a typo must never become a folder name or a silently ignored setting)."""

import subprocess
import sys

import pytest

from resources.paths import PROJECT_DIR
from tests.test_docs import modules_shown, scripts_shown

KNOWN_ENTRY_POINTS = [
    ["-m", "motion.blocks"],
    ["-m", "motion.importers.uea"],
    ["-m", "motion.importers.lasa"],
    ["-m", "motion.importers.csv_folder"],
    ["-m", "motion.importers.bvh_files"],
    ["-m", "pipelines.run_all"],
    ["benchmarks/ap_dense.py"],
    ["benchmarks/ap_sparse.py"],
    ["benchmarks/ap_incremental.py"],
    ["benchmarks/hmm_distance.py"],
    ["benchmarks/ap_threads.py"],
    ["benchmarks/pipeline.py"],
    ["benchmarks/label_free_candidates.py"],
    ["benchmarks/ap_leveraged.py"],
    ["benchmarks/ap_switch.py"],
    ["benchmarks/distance_blocks.py"],
]
# and every module and script the README and docs/ show
ENTRY_POINTS = sorted(
    {tuple(e) for e in KNOWN_ENTRY_POINTS}
    | {("-m", module) for module in modules_shown()}
    | {(script,) for script in scripts_shown()}
)


@pytest.mark.parametrize("entry", ENTRY_POINTS, ids=lambda e: e[-1])
def test_help_and_unknown_options(entry, tmp_path):
    entry = list(entry)

    def run(*args):
        return subprocess.run(
            [sys.executable, *entry, *args],
            cwd=tmp_path,
            env={"PYTHONPATH": str(PROJECT_DIR), "PATH": "/usr/bin:/bin"},
            capture_output=True,
            text=True,
            timeout=300,
        )

    entry[-1:] = [str(PROJECT_DIR / entry[-1])] if entry[-1].endswith(".py") else entry[-1:]
    shown = run("--help")
    assert shown.returncode == 0, shown.stderr
    assert "usage:" in shown.stdout
    assert list(tmp_path.iterdir()) == []  # --help wrote nothing
    refused = run("--no-such-option", "out", "in")  # positionals given: only the option is wrong
    assert refused.returncode == 2
    assert "unrecognized arguments: --no-such-option" in refused.stderr
    assert list(tmp_path.iterdir()) == []
