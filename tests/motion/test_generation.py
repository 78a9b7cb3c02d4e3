"""Generation from exemplars: rollouts to new starts, goals and durations, and how well an
exemplar regenerates its cluster's members."""

import numpy as np
import pandas as pd
import pytest

from motion.ap.engine import affinity_propagation
from motion.data.segmentation import SegmentationSettings, segment_dataset
from motion.library.generation import (
    channel_ranges,
    exemplar_dmps,
    fit_for_generation,
    generate_like,
    generate_motion,
    members_for_generation,
    regeneration_summary,
    regeneration_table,
    rmse_per_channel,
)
from motion.models.dmp.primitive import feature_matrix, fit_dmp
from motion.similarity.matrices import negative_euclidean


@pytest.fixture(scope="module")
def blocks_clusters(blocks):
    segments = segment_dataset(blocks, SegmentationSettings())
    S = negative_euclidean(feature_matrix([fit_dmp(s.times, s.values) for s in segments]))
    result = affinity_propagation(S, preference=-0.73)
    return segments, result


def test_a_segment_regenerated_towards_itself_is_close(blocks_clusters):
    segments, _ = blocks_clusters
    ranges = channel_ranges(segments)
    for segment in segments:
        dmp = fit_for_generation(segment, 10)
        error = rmse_per_channel(generate_like(dmp, segment), segment.values) / ranges
        assert error.max() < 0.01  # measured at most 0.0082 with the generation ridge 1e-3


def test_the_generation_ridge_reproduces_better_than_the_clustering_one(blocks_clusters):
    segments, _ = blocks_clusters
    ranges = channel_ranges(segments)

    def error(dmp, segment):
        return (rmse_per_channel(generate_like(dmp, segment), segment.values) / ranges).max()

    small = [error(fit_for_generation(s, 10), s) for s in segments]
    clustering = [error(fit_dmp(s.times, s.values, 10), s) for s in segments]
    assert np.median(small) < 0.5 * np.median(clustering)


def test_generate_reaches_a_new_goal_and_stretches_in_time(blocks_clusters):
    segments, _ = blocks_clusters
    dmp = fit_for_generation(segments[0], 10)
    goal = dmp.goal + np.array([0.1, 0.05])
    times, positions = generate_motion(dmp, goal=goal, duration=2 * dmp.duration)
    assert times[-1] == pytest.approx(2 * dmp.duration, rel=0.02)
    assert np.abs(positions[-1] - goal).max() < 0.01  # the phase ends at 0.99: near the goal
    # twice the duration at the same goal: the same path at half the speed
    _, normal = generate_motion(dmp)
    _, slow = generate_motion(dmp, duration=2 * dmp.duration)
    assert np.abs(slow[::2][: len(normal)] - normal).max() < 0.005


def test_generate_refuses_a_start_of_the_wrong_size(blocks_clusters):
    segments, _ = blocks_clusters
    dmp = fit_for_generation(segments[0], 10, channels=("y", "z"))
    with pytest.raises(ValueError, match="1 value.*2 channel"):
        generate_motion(dmp, start=np.array([0.0]))
    with pytest.raises(ValueError, match="duration"):
        generate_motion(dmp, duration=0)


def test_blocks_exemplars_regenerate_their_members_within_a_few_per_cent(blocks_clusters):
    segments, result = blocks_clusters
    dmps = exemplar_dmps(segments, result.exemplars, 10, ("y", "z"))
    table = regeneration_table(segments, result.labels, result.exemplars, dmps)
    summary = regeneration_summary(table)
    exemplar_rows = table[table["generator"] == "exemplar"]
    assert len(exemplar_rows) == len(segments)  # every member once per generator
    assert set(table["generator"]) == {"exemplar", "random member"}
    assert summary["exemplar_nrmse_median"] < 0.03  # measured 0.020
    assert summary["exemplar_nrmse_max"] < 0.10  # measured 0.080 (a z lift 1.5 cm lower)
    # the RMSE is the direct formula on the regenerated motion
    row = exemplar_rows.iloc[3]
    member = next(s for s in segments if s.segment_id == row["member"])
    source = next(s for s in segments if s.segment_id == row["source"])
    generated = generate_like(fit_for_generation(source, 10), member)
    assert row["rmse_y"] == pytest.approx(
        np.sqrt(np.mean((generated[:, 0] - member.values[:, 0]) ** 2))
    )


def test_a_big_cluster_is_regenerated_towards_a_seeded_sample_of_its_members(blocks_clusters):
    """Above at_most_members a cluster's rows are a seeded sample of its members (the same
    sample each time, rows equal to the full table's), the generators as without the cap."""
    segments, result = blocks_clusters
    dmps = exemplar_dmps(segments, result.exemplars, 10, ("y", "z"))
    full = regeneration_table(segments, result.labels, result.exemplars, dmps)
    capped = regeneration_table(segments, result.labels, result.exemplars, dmps, at_most_members=3)
    again = regeneration_table(segments, result.labels, result.exemplars, dmps, at_most_members=3)
    pd.testing.assert_frame_equal(capped, again)
    sizes = np.bincount(result.labels)
    for (cluster, generator), rows in capped.groupby(["cluster", "generator"]):
        assert len(rows) == min(3, sizes[cluster])
        same = full[(full["cluster"] == cluster) & (full["generator"] == generator)]
        assert set(rows["source"]) == set(same["source"])  # the same random member
        assert set(rows["member"]) <= set(same["member"])
        shown = members_for_generation(result.labels, cluster, 3)  # what the picture draws
        assert set(rows["member"]) == {segments[int(i)].segment_id for i in shown}
        expected = same.set_index("member").loc[rows["member"], "nrmse"].to_numpy()
        assert np.array_equal(rows["nrmse"].to_numpy(), expected)


@pytest.mark.parametrize("channels", [("y", "z"), ("y",)])
def test_the_overlays_draw_a_big_cluster_by_a_sample_of_its_members(
    blocks_clusters, monkeypatch, channels
):
    """The picture of the regenerated exemplars draws at most GENERATION_MEMBERS members of
    a cluster (two lines each: the member and its regeneration), every member below it: in the
    plane, one axes per cluster; over time (not two channels), one axes per channel with
    cluster j's lines inside its panel, j .. j + PANEL_WIDTH of x, on the panel's own scale."""
    from reports import plots

    segments, result = blocks_clusters
    dmps = exemplar_dmps(segments, result.exemplars, 10, ("y", "z"))
    planar = len(channels) == 2

    def lines_per_panel():
        fig = plots.regenerated_overlays(
            segments,
            result.labels,
            result.exemplars,
            lambda k, segment: generate_like(dmps[k], segment),
            channels,
            "overlays",
        )
        lines = [
            [line for collection in ax.collections for line in collection.get_segments()]
            for ax in fig.axes
        ]
        plots.close(fig)
        if planar:
            return [len(panel) for panel in lines]
        assert len(lines) == 1  # one channel: one row
        panels = [int(np.floor(line[0, 0])) for line in lines[0]]
        for line, panel in zip(lines[0], panels, strict=True):
            assert panel <= line[:, 0].min() and line[:, 0].max() <= panel + plots.PANEL_WIDTH
            assert 0 <= line[:, 1].min() and line[:, 1].max() <= 1  # on the panel's own scale
        return np.bincount(panels, minlength=len(sizes)).tolist()

    sizes = np.bincount(result.labels)
    assert lines_per_panel() == [2 * size for size in sizes]
    monkeypatch.setattr(plots, "GENERATION_MEMBERS", 3)
    assert lines_per_panel() == [2 * min(3, size) for size in sizes]
