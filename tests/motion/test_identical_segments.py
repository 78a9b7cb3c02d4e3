"""Identical segments are one group, in every model and at its default preference (issue 49:
two identical recordings gave dmp 2 clusters, and rocket and trajectory failed the run in the
preference sweep)."""

import warnings

import numpy as np
import pytest

from motion.ap.engine import affinity_propagation
from motion.ap.sweep import numeric_preference
from motion.data.capture import Recording
from motion.data.segmentation import Segment
from motion.models import MOTION_MODELS, in_dependency_order
from motion.settings import APSettings
from motion.similarity.matrices import Similarity


@pytest.mark.parametrize("copies", [2, 3])
def test_identical_segments_are_one_group_in_every_model(copies):
    t = np.linspace(0.0, 1.0, 40)
    values = np.column_stack([np.sin(3 * t), np.cos(2 * t)])
    recordings = [Recording(f"r{i}", ("y", "z"), t, values) for i in range(copies)]
    segments = [Segment(r.recording_id, r.recording_id, 0, len(t), t, values) for r in recordings]
    done = {}
    found = {}
    for model in in_dependency_order(list(MOTION_MODELS)):
        fit, compare = model.resolve({})
        upstream = {
            u: Similarity(u, done[u].matrix, segments, done[u].features, ()) for u in model.uses
        }
        done[model.id] = model.similarity(
            model.fit(segments, fit, ("y", "z"), None, upstream), segments, compare
        )
        settings = APSettings.resolve({}, model.id)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            preference, _ = numeric_preference(done[model.id].matrix, settings.preference)
            result = affinity_propagation(
                done[model.id].matrix, preference=preference, **settings.options()
            )
        found[model.id] = result.n_clusters
    assert found == {m.id: 1 for m in MOTION_MODELS}


def test_a_library_of_identical_segments_says_what_differs(tmp_path):
    """Its DMP library calls every differing input novel (the reach of its one cluster is 0;
    it was infinite, nothing novel); its rocket library has features without variance and
    refuses to recognise in one line (it matched noise 1000x out of range at distance 0)."""
    from motion.data.writing import write_dataset
    from motion.library import LibraryError, library_from_dataset, recognize
    from motion.models.datasets import load_dataset

    t = np.arange(40) / 30.0
    values = np.column_stack([np.sin(3 * t), np.cos(2 * t)])
    twins = [Recording(f"r{i}", ("y", "z"), t, values) for i in range(2)]
    write_dataset(tmp_path / "twins", twins, None, "fps = 30\npresegmented = true\n")
    dataset = load_dataset(tmp_path / "twins")
    other = Recording("other", ("y", "z"), t, values * 1000 + 5)

    library = library_from_dataset(dataset, "dmp")
    assert len(library.entries) == 1 and library.entries[0].threshold == 0.0
    table = recognize(library, [twins[0], other])
    assert table["novel"].tolist() == [False, True]

    with pytest.raises(LibraryError, match="training segments were identical") as refused:
        recognize(library_from_dataset(dataset, "rocket"), [other])
    assert "\n" not in str(refused.value)
