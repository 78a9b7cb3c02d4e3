"""Motion generation from exemplars: an exemplar's DMP rolled out to a new start, goal and
duration (the paper's "only the exemplar motion model needs to be stored").

Integration: the DMP's own equations (:mod:`motion.models.dmp.primitive`), explicit Euler with
``motion.models.dmp.primitive.SUBSTEPS`` (10) sub-steps per output sample, from ``y = start``, ``z =
0``; the canonical phase is the closed form. A new duration T' sets ``tau' = tau * T' / T``, which
stretches the motion in time without changing its shape.

A DMP for generation is fitted with its own, small ridge (``GENERATION_RIDGE``): the
clustering features keep the larger ridge (0.1, see :func:`motion.models.dmp.primitive.fit_dmp`),
which tames the weights but costs reproduction accuracy. How well an exemplar stands for its cluster
is measured by regenerating it towards every member's own start, goal and duration and comparing
with the member (:func:`regeneration_table`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pandas as pd

from motion.data.segmentation import Segment
from motion.models.dmp.primitive import DMP, fit_dmp, rollout
from motion.settings import GENERATION_RIDGE, RESEARCH_SAMPLE

# The most members of one cluster the regeneration table rolls a generator out towards: above
# it a seeded sample of that many (a rollout per member and generator: 200,000 rollouts took
# minutes at 100,008 segments, and the table's medians are as well estimated from 500). Every
# shared data set (at most 360 segments) lies below it.
GENERATION_MEMBERS = RESEARCH_SAMPLE

# the most frames one generated motion may have: refused before anything is allocated (a
# duration of 1e9 s at 100 Hz would need hundreds of GiB)
MAX_GENERATED_FRAMES = 1_000_000


def fit_for_generation(
    segment: Segment,
    n_basis: int,
    channels: tuple[str, ...] = (),
    ridge: float = GENERATION_RIDGE,
) -> DMP:
    """The DMP of ``segment`` fitted for reproduction (the small generation ridge)."""
    return fit_dmp(segment.times, segment.values, n_basis=n_basis, channels=channels, ridge=ridge)


def exemplar_dmps(
    segments: Sequence[Segment],
    exemplars: np.ndarray,
    n_basis: int,
    channels: tuple[str, ...] = (),
    ridge: float = GENERATION_RIDGE,
) -> list[DMP]:
    """The generation DMP of every cluster's exemplar, in cluster order (``exemplars`` (K,)
    segment indices): fitted once and shared by the regeneration table, its plot and the
    library (``motion.library.build_library``'s ``generation_dmps``)."""
    return [fit_for_generation(segments[int(e)], n_basis, channels, ridge) for e in exemplars]


def generate_motion(
    dmp: DMP,
    start: np.ndarray | None = None,
    goal: np.ndarray | None = None,
    duration: float | None = None,
    dt: float | None = None,
    max_frames: int = MAX_GENERATED_FRAMES,
) -> tuple[np.ndarray, np.ndarray]:
    """A DMP rolled out towards a new goal.

    Parameters
    ----------
    dmp : DMP
        A DMP fitted for generation (e.g. a library entry's).
    start, goal : ndarray of shape (C,), optional
        Start and goal positions in the data's units; default the demonstration's own.
    duration : float, optional
        Seconds; default the demonstration's.
    dt : float, optional
        Sample interval in seconds; default the demonstration's.
    max_frames : int, default 1,000,000
        The most frames a motion may have.

    Returns
    -------
    times : ndarray, shape (T,)
        Seconds from 0.
    positions : ndarray, shape (T, C)
        In the data's units.

    Raises
    ------
    ValueError
        Before allocating, for more than ``max_frames`` frames.
    """
    duration = dmp.duration if duration is None else float(duration)
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a finite number > 0 seconds, got {duration}")
    step = dmp.dt if dt is None else float(dt)
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"dt must be a finite number > 0 seconds, got {step}")
    if duration / step > max_frames:
        raise ValueError(
            f"{duration:g} s every {step:g} s is {duration / step:.3g} frames, more than "
            f"{max_frames} (a longer duration or a larger dt than a motion can have?)"
        )
    for name, value in (("start", start), ("goal", goal)):
        if value is not None and np.shape(value) != dmp.y0.shape:
            raise ValueError(
                f"{name} has {np.size(value)} value(s); the DMP has {dmp.y0.size} channel(s) "
                f"{list(dmp.channels) or ''}".rstrip()
            )
    tau = dmp.tau * duration / dmp.duration
    return rollout(dmp, y0=start, goal=goal, tau=tau, dt=dt)


def generate_like(dmp: DMP, segment: Segment) -> np.ndarray:
    """The DMP regenerated towards ``segment``'s own start, goal and duration, at the
    segment's frame times: positions (T, C) comparable frame by frame with ``segment.values``."""
    times = segment.times - segment.times[0]
    dt = float(np.median(np.diff(times)))
    generated_times, positions = generate_motion(
        dmp, segment.values[0], segment.values[-1], segment.duration, dt
    )
    return np.column_stack(
        [np.interp(times, generated_times, positions[:, c]) for c in range(positions.shape[1])]
    )


def rmse_per_channel(generated: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Root-mean-square difference (C,) between two (T, C) arrays, in the data's units."""
    return np.sqrt(np.mean((np.asarray(generated) - np.asarray(target)) ** 2, axis=0))


def channel_ranges(segments: Sequence[Segment]) -> np.ndarray:
    """Each channel's range (max - min) over all segments (C,); 1 where a channel never moves."""
    stacked = np.concatenate([s.values for s in segments])
    ranges = stacked.max(axis=0) - stacked.min(axis=0)
    return np.where(ranges > 0, ranges, 1.0)


def members_for_generation(
    labels: np.ndarray, cluster: int, at_most: int = GENERATION_MEMBERS, seed: int = 0
) -> np.ndarray:
    """The members (segment indices, increasing) of ``cluster`` in ``labels`` (n,) that a
    generator is rolled out towards: all of them up to ``at_most``, else a seeded sample of
    that many, the same for the same labels, cluster and seed (the regeneration table and its
    picture show the same members)."""
    members = np.flatnonzero(np.asarray(labels) == cluster)
    if len(members) <= at_most:
        return members
    rng = np.random.default_rng([seed, cluster])  # its own stream: the table's draws stay
    return np.sort(rng.choice(members, size=at_most, replace=False))


def regeneration_table(
    segments: Sequence[Segment],
    labels: np.ndarray,
    exemplars: np.ndarray,
    dmps: Sequence[DMP],
    ridge: float = GENERATION_RIDGE,
    seed: int = 0,
    at_most_members: int = GENERATION_MEMBERS,
) -> pd.DataFrame:
    """Every cluster's exemplar regenerated towards each member's start, goal and duration
    (a cluster of more than ``at_most_members``: towards a seeded sample of that many).

    ``labels`` (n,) cluster of each segment, ``exemplars`` (K,) the exemplar's segment index
    per cluster, ``dmps`` (K,) their generation DMPs (:func:`exemplar_dmps`). For comparison,
    the same for one non-exemplar member per cluster chosen at random (``seed``; clusters of one
    segment have none), fitted like the exemplars (their n_basis and channels, ``ridge``). One
    row per (generator, member):
    ``cluster``, ``generator`` ("exemplar" | "random member"), ``source`` and ``member``
    (segment ids), ``rmse_<channel>`` in the data's units, ``nrmse_<channel>`` divided by the
    channel's range over the data set, and ``nrmse`` the worst channel's.
    """
    labels, exemplars = np.asarray(labels), np.asarray(exemplars, dtype=int)
    if len(dmps) != len(exemplars):
        raise ValueError(f"{len(dmps)} exemplar DMPs for {len(exemplars)} exemplars")
    ranges = channel_ranges(segments)
    rng = np.random.default_rng(seed)
    rows = []
    for cluster, exemplar in enumerate(exemplars):
        members = np.flatnonzero(labels == cluster)
        generators = [("exemplar", int(exemplar))]
        others = members[members != exemplar]
        if others.size:
            generators.append(("random member", int(rng.choice(others))))
        members = members_for_generation(labels, cluster, at_most_members, seed)
        for role, source in generators:
            dmp = dmps[cluster]
            if role != "exemplar":
                dmp = fit_for_generation(segments[source], dmp.n_basis, dmp.channels, ridge)
            channels = dmp.channels or tuple(str(c) for c in range(dmp.y0.size))
            for member in members:
                segment = segments[int(member)]
                error = rmse_per_channel(generate_like(dmp, segment), segment.values)
                row = {
                    "cluster": cluster,
                    "generator": role,
                    "source": segments[source].segment_id,
                    "member": segment.segment_id,
                }
                row.update({f"rmse_{c}": float(e) for c, e in zip(channels, error, strict=True)})
                normalised = error / ranges
                row.update(
                    {f"nrmse_{c}": float(e) for c, e in zip(channels, normalised, strict=True)}
                )
                row["nrmse"] = float(normalised.max())
                rows.append(row)
    return pd.DataFrame(rows)


def regeneration_summary(table: pd.DataFrame) -> dict[str, float]:
    """Median and worst ``nrmse`` per generator: keys ``exemplar_nrmse_median``,
    ``exemplar_nrmse_max``, ``random_member_nrmse_median``, ``random_member_nrmse_max``."""
    summary = {}
    for role, prefix in (("exemplar", "exemplar"), ("random member", "random_member")):
        errors = table.loc[table["generator"] == role, "nrmse"]
        summary[f"{prefix}_nrmse_median"] = float(errors.median()) if len(errors) else np.nan
        summary[f"{prefix}_nrmse_max"] = float(errors.max()) if len(errors) else np.nan
    return summary
