"""The block-stacking data set: the paper's video experiment, rebuilt as a seeded simulation.

A camera watches a table with two blocks (5 cm cubes), one left (y about -0.30 m) and one right
(y about +0.30 m) of the middle. In each of 12 episodes a person moves both blocks to the middle
and stacks them: either the left block first (it lands on the table: motion ``LR``, then the
right block is placed on top of it: ``RLt``) or the right block first (``RL``, then ``LRt``).
The tracker reports each block's centre (y, z) in metres at 30 fps, and every tracked move is
one recording with rest before and after it, so segmentation has real work to do: 4 motion types
x 6 = 24 recordings.

Human-like variation: minimum-jerk position profiles; move durations 1.0-1.7 s; start points
scattered by a few centimetres; lift heights that vary per demonstration (higher when the block
has to clear the other one); the lift peaks a little before mid-motion; a slower, careful descent
when placing on top; 1 mm Gaussian tracking noise. Two mild outliers as in the paper: one RLt
that starts slowly and then speeds up, one LRt with a more pronounced peak.

Regenerate the committed files with ``python -m motion.data.blocks data/blocks``. A data set of any
size for scale runs: ``python -m motion.data.blocks OUT --copies N`` writes N x 24 recordings, copy
c drawn with seed ``seed + c`` (copy 0 is the committed data set), recording ids ``c0001-rec01``...
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from motion.data.capture import LabelledInterval, Recording
from motion.data.writing import write_dataset

FPS = 30.0
BLOCK = 0.05  # block edge, m; a block's centre rests at z = BLOCK / 2 on the table
SEED = 1  # the parameter ranges above were tuned on several seeds; see docs/findings.md
NOISE = 0.001  # tracking noise, m (standard deviation)
# The default preference recorded in dataset.toml: the geometric middle of the 4-cluster range
# that preference_sweep_dmp reports for this data (tests check that it still lies inside).
DEFAULT_PREFERENCE = -0.73

DATASET_TOML = f"""\
description = "Two blocks moved to the middle and stacked, tracked in (y, z)"
source = "simulated with seed {SEED} by python -m motion.data.blocks data/blocks"
fps = {FPS:g}
units = "m"
presegmented = false

[defaults]
# segmentation: a frame moves when a channel changes by more than `threshold` metres
# across `window` frames; shorter runs than `min_length` frames are jitter
threshold = 0.01
window = 5
min_length = 10
pad = 3

[defaults.dmp]
n_basis = 10
"""
DMP_PREFERENCE_LINES = f"""\
# inside the stable 4-cluster range of preference_sweep_dmp (LR, LRt, RL, RLt)
preference = "{DEFAULT_PREFERENCE:g}"
"""


def minimum_jerk(s: np.ndarray) -> np.ndarray:
    """Minimum-jerk progress 10 s^3 - 15 s^4 + 6 s^5 for s in [0, 1]."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s**2)


def lift_profile(s: np.ndarray, peak_at: float) -> np.ndarray:
    """A smooth bump in [0, 1], zero with zero slope at s = 0 and 1, maximal at ``peak_at``."""
    s = np.clip(s, 0.0, 1.0)
    a = 2.0
    b = a * (1.0 - peak_at) / peak_at
    bump = s**a * (1.0 - s) ** b
    return bump / (peak_at**a * (1.0 - peak_at) ** b)


def block_move(
    rng: np.random.Generator,
    kind: str,
    *,
    speed_up: bool = False,
    extra_peak: float = 0.0,
) -> np.ndarray:
    """One recording (T, 2) of (y, z) in metres at FPS: rest, the move of type ``kind``, rest."""
    from_left = kind.startswith("LR")
    on_top = kind.endswith("t")
    y_start = (-0.50 if from_left else 0.50) + rng.uniform(-0.02, 0.02)
    y_goal = rng.uniform(-0.01, 0.01)
    z_start = BLOCK / 2
    z_goal = BLOCK / 2 + (BLOCK if on_top else 0.0)
    height = (rng.uniform(0.14, 0.16) if on_top else rng.uniform(0.05, 0.07)) + extra_peak
    duration = rng.uniform(1.0, 1.7)
    peak_at = rng.uniform(0.40, 0.45)

    rest_before, rest_after = rng.uniform(0.5, 1.0), rng.uniform(0.5, 1.0)
    n_frames = int(round((rest_before + duration + rest_after) * FPS))
    t = np.arange(n_frames) / FPS
    s = np.maximum((t - rest_before) / duration, 0.0)  # motion progress, > 1 after the move
    if speed_up:  # slow start, then faster: a time warp with zero slope at the start
        s = s**1.3
    progress = minimum_jerk(s)
    y = y_start + (y_goal - y_start) * progress
    # Placing on top is careful: the height profile lands later than the sideways motion ends.
    landing = minimum_jerk(s / (1.15 if on_top else 1.0))
    z = z_start + (z_goal - z_start) * landing + height * lift_profile(s, peak_at)
    positions = np.column_stack([y, z])
    return positions + rng.normal(0.0, NOISE, positions.shape)


def generate(seed: int = SEED) -> tuple[list[Recording], list[LabelledInterval]]:
    """The 24 recordings and their labels, recording ids rec01..rec24 in shuffled order."""
    rng = np.random.default_rng(seed)
    episodes = ["left_first"] * 6 + ["right_first"] * 6
    moves = []
    for number, episode in enumerate(episodes):
        first, second = ("LR", "RLt") if episode == "left_first" else ("RL", "LRt")
        moves.append((first, {}))
        outlier = {}
        if second == "RLt" and number == 2:
            outlier = {"speed_up": True}
        if second == "LRt" and number == 9:
            outlier = {"extra_peak": 0.03}
        moves.append((second, outlier))
    order = rng.permutation(len(moves))
    recordings, labels = [], []
    for position, index in enumerate(order):
        kind, outlier = moves[index]
        recording_id = f"rec{position + 1:02d}"
        values = block_move(rng, kind, **outlier)
        times = np.arange(values.shape[0]) / FPS
        recordings.append(Recording(recording_id, ("y", "z"), times, values))
        labels.append(LabelledInterval(recording_id, kind))
    return recordings, labels


def generate_copies(
    copies: int, seed: int = SEED
) -> tuple[list[Recording], list[LabelledInterval]]:
    """``copies`` x 24 recordings and their labels: copy c is :func:`generate` with seed
    ``seed + c``, its ids prefixed ``c<c+1>-`` (zero-padded) so that all are unique."""
    if copies < 1:
        raise ValueError(f"copies must be at least 1, got {copies}")
    width = max(4, len(str(copies)))
    recordings, labels = [], []
    for copy in range(copies):
        prefix = f"c{copy + 1:0{width}d}-"
        some, their_labels = generate(seed + copy)
        recordings += [replace(r, recording_id=prefix + r.recording_id) for r in some]
        labels += [replace(lab, recording_id=prefix + lab.recording_id) for lab in their_labels]
    return recordings, labels


def write_blocks(path: Path, seed: int = SEED, copies: int = 1) -> int:
    """Write the data set in the capture format to folder ``path`` (``copies`` > 1: the
    scale data set of :func:`generate_copies`); returns the number of recordings."""
    if copies == 1:
        recordings, labels = generate(seed)
    else:
        recordings, labels = generate_copies(copies, seed)
    settings = DATASET_TOML + DMP_PREFERENCE_LINES
    if seed != SEED or copies != 1:
        how = f"--seed {seed}" + (f" --copies {copies}" if copies != 1 else "")
        settings = settings.replace(
            f"seed {SEED} by python -m motion.data.blocks data/blocks",
            f"seed {seed} by python -m motion.data.blocks {how}",
        )
    if copies != 1:  # a number chosen at 24 segments; the copies take dmp's size-free rule
        settings = settings.replace(DMP_PREFERENCE_LINES, "")
    # micrometres, as the files have always held (the writer keeps every digit it is given)
    recordings = [replace(r, values=np.round(r.values, 6)) for r in recordings]
    write_dataset(Path(path), recordings, labels, settings)
    return len(recordings)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m motion.data.blocks",
        description="Write the simulated block-stacking data set in the capture format.",
    )
    parser.add_argument("out", type=Path, help="data-set folder to write, e.g. data/blocks")
    parser.add_argument("--seed", type=int, default=SEED, help=f"random seed (default {SEED})")
    parser.add_argument(
        "--copies",
        type=int,
        default=1,
        help="write this many seeded copies (24 recordings each, unique ids): a data set of "
        "any size for scale runs (default 1: the data set itself)",
    )
    args = parser.parse_args(argv)
    if args.copies < 1:
        parser.error(f"--copies must be at least 1, got {args.copies}")
    count = write_blocks(args.out, seed=args.seed, copies=args.copies)
    print(f"wrote {count} recordings to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
