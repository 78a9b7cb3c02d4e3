"""The public API of ``motion/`` that users call without the pipeline (the library, loading a
data set, the AP engine, generation, the sweeps) is documented in one convention, numpydoc as
scikit-learn and aeon use (issue 38): a summary line, then ``Parameters`` naming every
argument of the signature with its type (and shape where it is an array), then ``Returns``
(or ``Raises`` for a check that returns nothing)."""

import inspect
import re

import pytest

import motion.library
from motion.ap import engine as affinity
from motion.ap import sweep
from motion.ap import target_k as ap_for_k
from motion.data import capture
from motion.library import generation
from motion.models import datasets

PUBLIC_API = [
    *(
        getattr(motion.library, name)
        for name in motion.library.__all__
        if inspect.isfunction(getattr(motion.library, name))
    ),
    affinity.affinity_propagation,
    datasets.load_dataset,
    capture.read_recording_csv,
    generation.generate_motion,
    sweep.sweep_preferences,
    sweep.numeric_preference,
    ap_for_k.preference_for_k,
]


def sections(doc: str) -> dict[str, str]:
    """A numpydoc docstring's sections by title ('' the text before the first)."""
    found, title, lines = {}, "", []
    rows = doc.splitlines()
    i = 0
    while i < len(rows):
        if i + 1 < len(rows) and rows[i + 1].strip() and set(rows[i + 1].strip()) == {"-"}:
            found[title] = "\n".join(lines)
            title, lines = rows[i].strip(), []
            i += 2
            continue
        lines.append(rows[i])
        i += 1
    found[title] = "\n".join(lines)
    return found


def documented_parameters(text: str) -> set[str]:
    """The names a Parameters section documents: 'name : type' lines, 'a, b : type' and
    '**options'."""
    names = set()
    for line in text.splitlines():
        if line and not line.startswith(" "):
            head = line.split(" : ", 1)[0]
            names.update(n.strip().lstrip("*") for n in head.split(","))
    return names


@pytest.mark.parametrize("function", PUBLIC_API, ids=lambda f: f"{f.__module__}.{f.__name__}")
def test_the_public_api_is_documented_in_numpydoc(function):
    doc = inspect.getdoc(function)
    assert doc, "no docstring"
    parts = sections(doc)
    assert parts[""].strip(), "no summary"
    wanted = [
        name for name in inspect.signature(function).parameters if name not in ("self", "cls")
    ]
    if wanted:
        assert "Parameters" in parts, "no Parameters section"
        missing = set(wanted) - documented_parameters(parts["Parameters"])
        assert not missing, f"parameters not documented: {sorted(missing)}"
        for line in parts["Parameters"].splitlines():
            if line and not line.startswith(" ") and not line.startswith("**"):
                assert re.match(r"^[\w, ]+ : \S", line), f"no type: {line!r}"
    assert "Returns" in parts or "Raises" in parts, "no Returns (or Raises) section"


def test_the_check_sees_an_undocumented_parameter():
    def f(a, b):
        """Summary.

        Parameters
        ----------
        a : int
            One.

        Returns
        -------
        int
        """

    parts = sections(inspect.getdoc(f))
    assert documented_parameters(parts["Parameters"]) == {"a"}  # b is missing
