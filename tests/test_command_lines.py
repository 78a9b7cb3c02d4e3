"""Every `python -m` entry point answers --help without side effects and refuses unknown
options (a typo must never become a folder name or a silently ignored setting)."""

import os
import runpy
import subprocess
import sys
import warnings

import pytest

from resources.paths import PROJECT_DIR
from tests.test_docs import modules_shown, scripts_shown

KNOWN_ENTRY_POINTS = [
    ["-m", "motion.data.blocks"],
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
    ["benchmarks/suite_processes.py"],
]
# and every module and script the README and docs/ show
ENTRY_POINTS = sorted(
    {tuple(e) for e in KNOWN_ENTRY_POINTS}
    | {("-m", module) for module in modules_shown()}
    | {(script,) for script in scripts_shown()}
)


# Two entry points are also checked as real processes (what a user's shell runs, with the
# project on PYTHONPATH only); the rest run in this process (runpy, as `python -m` does), which
# saves two interpreter starts and the imports of each.
IN_PROCESSES = {("-m", "pipelines.run_all"), ("benchmarks/ap_dense.py",)}


def run_as_a_process(entry: list[str], args: list[str], folder) -> tuple[int, str, str]:
    if entry[-1].endswith(".py"):
        entry = [*entry[:-1], str(PROJECT_DIR / entry[-1])]
    done = subprocess.run(
        [sys.executable, *entry, *args],
        cwd=folder,
        env={"PYTHONPATH": str(PROJECT_DIR), "PATH": "/usr/bin:/bin"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    return done.returncode, done.stdout, done.stderr


def run_here(entry: list[str], args: list[str], folder, monkeypatch, capsys):
    """``python <entry> <args>`` in this process, in ``folder``: (exit status, stdout, stderr).
    The environment, sys.path and sys.argv are put back afterwards."""
    monkeypatch.chdir(folder)
    monkeypatch.setattr(sys, "argv", [entry[-1], *args])
    monkeypatch.setattr(sys, "path", list(sys.path))
    environment = dict(os.environ)
    capsys.readouterr()
    try:
        with warnings.catch_warnings():  # runpy: "found in sys.modules ... prior to execution"
            warnings.simplefilter("ignore", RuntimeWarning)
            if entry[0] == "-m":
                runpy.run_module(entry[1], run_name="__main__", alter_sys=True)
            else:
                runpy.run_path(str(PROJECT_DIR / entry[0]), run_name="__main__")
        code = 0
    except SystemExit as exit_:
        code = exit_.code if isinstance(exit_.code, int) else int(exit_.code is not None)
    finally:
        os.environ.clear()
        os.environ.update(environment)
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("entry", ENTRY_POINTS, ids=lambda e: e[-1])
def test_help_and_unknown_options(entry, tmp_path, monkeypatch, capsys):
    entry = list(entry)

    def run(*args):
        if tuple(entry) in IN_PROCESSES:
            return run_as_a_process(entry, list(args), tmp_path)
        return run_here(entry, list(args), tmp_path, monkeypatch, capsys)

    code, out, err = run("--help")
    assert code == 0, err
    assert "usage:" in out
    assert list(tmp_path.iterdir()) == []  # --help wrote nothing
    code, out, err = run("--no-such-option", "out", "in")  # positionals: only the option is wrong
    assert code == 2
    assert "unrecognized arguments: --no-such-option" in err
    assert list(tmp_path.iterdir()) == []


def test_both_forms_are_checked():
    """The real-process check covers entry points the lists above hold."""
    assert IN_PROCESSES <= set(ENTRY_POINTS)
