"""The committed block-stacking data set is exactly what the seeded generator writes."""

import filecmp

from motion.blocks import DEFAULT_PREFERENCE, write_blocks


def test_committed_files_equal_a_fresh_generation(tmp_path, blocks_path):
    write_blocks(tmp_path / "blocks")
    names = sorted(p.name for p in (blocks_path / "recordings").iterdir())
    assert len(names) == 24
    same, different, missing = filecmp.cmpfiles(
        blocks_path / "recordings", tmp_path / "blocks" / "recordings", names, shallow=False
    )
    assert different == [] and missing == []
    for name in ("labels.csv", "dataset.toml"):
        assert (blocks_path / name).read_text() == (tmp_path / "blocks" / name).read_text()


def test_four_motion_types_six_each(blocks):
    counts = {}
    for label in blocks.labels:
        counts[label.label] = counts.get(label.label, 0) + 1
    assert counts == {"LR": 6, "LRt": 6, "RL": 6, "RLt": 6}
    assert float(blocks.defaults["dmp"]["preference"]) == DEFAULT_PREFERENCE


def test_moves_go_the_labelled_way(blocks):
    for label in blocks.labels:
        values = blocks.recording(label.recording_id).values
        y_start, y_end = values[:5, 0].mean(), values[-5:, 0].mean()
        z_start, z_end = values[:5, 1].mean(), values[-5:, 1].mean()
        assert (y_end > y_start) == label.label.startswith("LR")
        assert (z_end - z_start > 0.03) == label.label.endswith("t")  # on top: 5 cm higher
