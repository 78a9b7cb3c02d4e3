"""The capture check's minimum number of frames: a data-set setting with its reason, the
models' own needs, and a refusal that names the recordings, the minimum and why."""

from assets_defs.checks import frames_needed, short_recordings_text
from motion.importers.uea import import_ts
from motion.models import MOTION_MODELS
from motion.models.datasets import load_dataset
from tests.conftest import SHARED_DATA_DIR


def test_pendigits_is_refused_by_default_naming_recordings_minimum_and_reason(tmp_path):
    folder = tmp_path / "pendigits"
    import_ts([SHARED_DATA_DIR / "pendigits" / "PenDigits.ts"], folder, fps=8, per_class=3)
    text = short_recordings_text(load_dataset(folder))
    assert text.startswith("30 of 30 recordings of pendigits have fewer than 10 frames")
    assert "(8)" in text and "PenDigits_" in text
    assert "min_frames = 10 (the library default" in text and "DMP" in text

    with open(folder / "dataset.toml", "a") as toml:
        toml.write("\n[defaults]\nmin_frames = 8\n")
    dataset = load_dataset(folder)
    assert frames_needed(dataset) == (8, frames_needed(dataset)[1])
    assert "dataset.toml" in frames_needed(dataset)[1]
    assert short_recordings_text(dataset) is None


def test_a_models_own_need_wins_over_a_lower_setting(tmp_path):
    folder = tmp_path / "short"
    (folder / "recordings").mkdir(parents=True)
    (folder / "recordings" / "r1.csv").write_text("x\n0\n1\n")
    (folder / "dataset.toml").write_text("fps = 10\n[defaults]\nmin_frames = 2\n")
    dataset = load_dataset(folder)
    most = max(m.min_frames for m in MOTION_MODELS)
    assert most == 3  # the DMP's fit: velocity and acceleration
    needed, reason = frames_needed(dataset)
    assert needed == 3 and "the dmp model's fit needs 3" in reason
    assert "r1 (2)" in short_recordings_text(dataset)
