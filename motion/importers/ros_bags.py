"""ROS bags (ROS 2 rosbag2 in SQLite or MCAP, and ROS 1 ``.bag``) into a capture-format data set.

One topic is read from every bag:

- ``sensor_msgs/msg/JointState``: one channel per joint, the position (radians or metres, as
  the robot publishes it), named by the joint; ``--velocities`` adds ``<joint>_velocity``.
  Joints are matched by name in every message, so joints that reorder between messages stay
  in their channels, and a joint that is missing from some messages is a gap (below).
- ``geometry_msgs/msg/PoseStamped`` and ``geometry_msgs/msg/TransformStamped``: the position
  ``x, y, z`` and the orientation quaternion ``qx, qy, qz, qw`` (its sign kept continuous,
  because q and -q are the same orientation).

Frame times come from the messages' header stamps, not the times the recorder received them
(when every stamp of a bag is zero, the publisher did not set them, and the receive times are
used with a warning). A channel missing for at most ``--max-gap`` seconds (default 0.1 s) is
interpolated; a channel missing longer in any bag is left out of every recording, with one
warning naming it.

One recording per bag (its folder or file name), or, with ``--cut-topic``, one per stretch
that starts at a message of that topic: demonstration k, after the k-th cut, is
``<bag>_00k`` (``<bag>_001``, ``<bag>_002``, ...), and the stretch before the first cut, if it
holds messages, ``<bag>_000``; the data set is then pre-segmented (each stretch is one motion).
A cut topic whose messages all lie outside the recorded topic's time span is on another clock
(its receive times against simulated header stamps): refused, naming both.

Some header stamps zero (not set, or set only later): every message's receive time is used,
with a warning counting them; stamps spanning more than ten times the recording (different
clocks) are refused; messages arriving out of stamp order are put in order, with a count.

The bags are read by the ``rosbags`` package (pure Python; no ROS installation). Every bag is
read and checked before anything is written.

    python -m motion.importers.ros_bags OUT_FOLDER BAG [BAG ...] --topic /joint_states
        [--labels FILE] [--velocities] [--cut-topic /demo_start] [--max-gap 0.1]
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from motion.data.capture import CaptureError, Recording
from motion.importers import fill_gaps_or_leave_out, run_import, warn_on_stderr, write_imported

ROS_MAX_GAP_SECONDS = 0.1  # seconds a channel may be missing and still be interpolated
JOINT_STATE = "sensor_msgs/msg/JointState"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"
SUPPORTED_TYPES = (JOINT_STATE, POSE_STAMPED, TRANSFORM_STAMPED)
POSE_CHANNELS = ("x", "y", "z", "qx", "qy", "qz", "qw")
QUATERNION = ("qx", "qy", "qz", "qw")


@dataclass(frozen=True)
class TopicSamples:
    """The messages of one topic of one bag, in time order.

    Shapes: ``times`` (T,) seconds since the first message; ``values`` (T, C) with NaN where a
    message did not hold the channel; ``cuts`` seconds (same clock) of the cut topic's messages.
    """

    bag: Path
    channels: tuple[str, ...]
    times: np.ndarray
    values: np.ndarray
    cuts: np.ndarray


def bag_name(bag: Path) -> str:
    """The recording id of a bag: a rosbag2 folder's name or a ROS 1 file's stem."""
    return bag.name if bag.is_dir() else bag.stem


def read_topic(
    bag: Path,
    topic: str,
    *,
    velocities: bool = False,
    cut_topic: str | None = None,
    warn=warn_on_stderr,
) -> TopicSamples:
    """The samples of ``topic`` in one bag (a rosbag2 folder or a ROS 1 ``.bag`` file)."""
    bag = Path(bag)
    if not bag.exists():
        raise CaptureError(f"{bag}: no such bag (a rosbag2 folder or a ROS 1 .bag file)")
    if bag.is_file() and bag.suffix in (".db3", ".mcap"):
        raise CaptureError(f"{bag}: give the rosbag2 folder that holds this file and its metadata")
    stamps, received, samples, cut_times = [], [], [], []
    try:
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
            topics = {c.topic: c.msgtype for c in reader.connections}
            if topic not in topics:
                raise CaptureError(f"{bag}: no topic {topic!r}; the bag has {sorted(topics)}")
            msgtype = topics[topic]
            if msgtype not in SUPPORTED_TYPES:
                raise CaptureError(
                    f"{bag}: topic {topic!r} is {msgtype}; supported: {', '.join(SUPPORTED_TYPES)}"
                )
            if cut_topic is not None and cut_topic not in topics:
                raise CaptureError(
                    f"{bag}: no cut topic {cut_topic!r}; the bag has {sorted(topics)}"
                )
            wanted = [c for c in reader.connections if c.topic in (topic, cut_topic)]
            for number, (connection, log_time, raw) in enumerate(reader.messages(wanted), 1):
                message = reader.deserialize(raw, connection.msgtype)
                stamp = _stamp(message)
                if connection.topic == cut_topic:
                    # a marker without a header stamp (std_msgs/String, ...) cuts at its arrival
                    cut_times.append((stamp or log_time * 1e-9, log_time * 1e-9, bool(stamp)))
                    continue
                where = f"{bag}: topic {topic!r}, message {number}"
                samples.append(_sample(message, msgtype, velocities, where))
                stamps.append(stamp)
                received.append(log_time * 1e-9)
    except CaptureError:
        raise
    except Exception as error:  # noqa: BLE001 - rosbags' reader, storage and serde errors
        raise CaptureError(
            f"{bag}: not a readable ROS bag ({type(error).__name__}: {error})"
        ) from None
    if len(samples) < 2:
        raise CaptureError(
            f"{bag}: topic {topic!r} has {len(samples)} message(s); a motion needs two"
        )

    times = np.array(stamps, dtype=float)
    received = np.array(received, dtype=float)
    cuts = np.array([c[0] for c in cut_times], dtype=float)
    clock = "header stamps"
    unset = int(np.sum(times == 0))
    if unset:
        warn(
            f"warning: {bag}: {unset} of {len(times)} header stamp(s) on {topic!r} are zero (the "
            "publisher does not set them"
            + ("" if unset == len(times) else ", or not from the start")
            + "); using the times the recorder received every message instead"
        )
        times, clock = received, "receive times"
        cuts = np.array([c[1] for c in cut_times], dtype=float)
    stamp_span, receive_span = np.ptp(times), np.ptp(received)
    if stamp_span > 10 * receive_span + 1.0:
        raise CaptureError(
            f"{bag}: the header stamps on {topic!r} span {stamp_span:.4g} s, the recording "
            f"{receive_span:.4g} s: stamps from different clocks (fix the publisher's stamps)"
        )
    backwards = int(np.sum(np.diff(times) < 0))
    if backwards:
        warn(
            f"warning: {bag}: {backwards} message(s) on {topic!r} arrive with an earlier stamp "
            "than the one before; put in stamp order"
        )
    order = np.argsort(times, kind="stable")
    times, samples = times[order], [samples[k] for k in order]
    repeated = np.flatnonzero(np.diff(times) <= 0) + 1
    if len(repeated):
        warn(
            f"warning: {bag}: {len(repeated)} message(s) on {topic!r} repeat a header stamp; "
            "the first of each is kept"
        )
        keep = np.setdiff1d(np.arange(len(times)), repeated)
        times, samples = times[keep], [samples[k] for k in keep]
    if len(cuts) and (cuts.max() < times[0] or cuts.min() > times[-1]):
        cut_clock = "header stamps" if all(c[2] for c in cut_times) else "receive times"
        raise CaptureError(
            f"{bag}: the cut topic {cut_topic!r}'s {len(cuts)} message(s) lie at "
            f"{cuts.min():.6g} .. {cuts.max():.6g} s ({cut_clock}), {topic!r}'s at "
            f"{times[0]:.6g} .. {times[-1]:.6g} s ({clock}): not one clock (simulated time?), "
            "so no cut falls inside the recording"
        )

    channels: dict[str, None] = {}
    for sample in samples:
        channels.update(dict.fromkeys(sample))
    values = np.full((len(samples), len(channels)), np.nan)
    index = {name: c for c, name in enumerate(channels)}
    for k, sample in enumerate(samples):
        for name, value in sample.items():
            values[k, index[name]] = value
    start = times[0]
    return TopicSamples(bag, tuple(channels), times - start, values, np.sort(cuts) - start)


def _stamp(message) -> float:
    """Seconds of a message's header stamp; 0.0 when it has no header (or it is unset)."""
    header = getattr(message, "header", None)
    if header is None:
        return 0.0
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def _sample(message, msgtype: str, velocities: bool, where: str) -> dict[str, float]:
    """The channels of one message: name -> value."""
    if msgtype == JOINT_STATE:
        names = [str(name).strip() for name in message.name]
        if len(message.position) != len(names):
            raise CaptureError(
                f"{where}: {len(names)} joint names but {len(message.position)} positions"
            )
        if len(set(names)) != len(names):
            raise CaptureError(f"{where}: joint names repeat: {names}")
        sample = dict(zip(names, map(float, message.position), strict=True))
        if velocities:
            if len(message.velocity) != len(names):
                raise CaptureError(
                    f"{where}: --velocities, but the message has {len(message.velocity)} "
                    f"velocities for {len(names)} joints"
                )
            for name, value in zip(names, message.velocity, strict=True):
                sample[f"{name}_velocity"] = float(value)
        return sample
    if msgtype == POSE_STAMPED:
        position, orientation = message.pose.position, message.pose.orientation
    else:
        position, orientation = message.transform.translation, message.transform.rotation
    return dict(
        zip(
            POSE_CHANNELS,
            (
                position.x,
                position.y,
                position.z,
                orientation.x,
                orientation.y,
                orientation.z,
                orientation.w,
            ),
            strict=True,
        )
    )


def continuous_quaternions(quaternions: np.ndarray) -> np.ndarray:
    """``quaternions`` (T, 4), (x, y, z, w), with the first frame's w >= 0 and each later sign
    chosen to be nearest the previous frame's."""
    out = np.array(quaternions, dtype=float)
    if out[0, 3] < 0:
        out[0] = -out[0]
    for k in range(1, len(out)):
        if np.dot(out[k], out[k - 1]) < 0:
            out[k] = -out[k]
    return out


def import_ros_bags(
    bags: list[Path],
    out: Path,
    *,
    topic: str,
    labels: Path | None = None,
    velocities: bool = False,
    cut_topic: str | None = None,
    max_gap_s: float = ROS_MAX_GAP_SECONDS,
    warn=warn_on_stderr,
) -> int:
    """Write ``topic`` of every bag as data set ``out``; returns the count of recordings."""
    if not bags:
        raise CaptureError("no bags given")
    if not 0 <= max_gap_s < float("inf"):
        raise CaptureError(f"--max-gap must be a finite number of seconds >= 0, got {max_gap_s}")
    read = [
        read_topic(Path(b), topic, velocities=velocities, cut_topic=cut_topic, warn=warn)
        for b in bags
    ]
    wanted = list(dict.fromkeys(name for samples in read for name in samples.channels))
    sources = [
        (
            samples.bag,
            float(np.median(np.diff(samples.times))),
            {
                name: (samples.values[:, [c]], ~np.isnan(samples.values[:, c]))
                for c, name in enumerate(samples.channels)
            },
        )
        for samples in read
    ]
    filled, kept = fill_gaps_or_leave_out(
        sources, wanted, max_gap_s=max_gap_s, what="channel", warn=warn
    )
    kept = tuple(kept)
    if not kept:
        raise CaptureError(f"every channel of {topic!r} is missing for longer than --max-gap")

    recordings, sources = [], []
    for samples, columns in zip(read, filled, strict=True):
        values = np.column_stack([columns[name][:, 0] for name in kept])
        if all(q in kept for q in QUATERNION):
            q = [kept.index(name) for name in QUATERNION]
            values[:, q] = continuous_quaternions(values[:, q])
        pieces = _pieces(samples, kept, values, cut_topic, warn)
        recordings.extend(pieces)
        sources.extend([samples.bag] * len(pieces))
    settings = (
        f'description = "imported from {len(bags)} ROS bag(s): topic {topic}"\n'
        'source = "python -m motion.importers.ros_bags"\n'
        f"presegmented = {'true' if cut_topic else 'false'}\n"
    )
    write_imported(out, recordings, settings, sources=sources, labels=labels)
    return len(recordings)


def _pieces(samples: TopicSamples, channels, values, cut_topic, warn) -> list[Recording]:
    """One recording of the whole bag, or one per stretch between the cut topic's messages."""
    name = bag_name(samples.bag)
    if cut_topic is None:
        return [Recording(name, channels, samples.times, values)]
    if len(samples.cuts) == 0:
        raise CaptureError(f"{samples.bag}: no message on the cut topic {cut_topic!r}")
    # piece k: after the k-th cut (demonstration k, <bag>_00k); 0: before the first cut
    piece = np.searchsorted(samples.cuts, samples.times, side="right")
    recordings = []
    for k in np.unique(piece):
        rows = piece == k
        if rows.sum() < 2:
            warn(f"warning: {samples.bag}: stretch {k} holds one message; left out")
            continue
        times = samples.times[rows]
        recordings.append(Recording(f"{name}_{k:03d}", channels, times - times[0], values[rows]))
    return recordings


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Import one topic of ROS bags (ROS 1 and 2).")
    parser.add_argument("out", type=Path, help="data-set folder to write, e.g. data/robot")
    parser.add_argument("bags", type=Path, nargs="+", help="rosbag2 folders or ROS 1 .bag files")
    parser.add_argument("--topic", help="the topic to read (needed), e.g. /joint_states")
    parser.add_argument("--labels", type=Path, help="labels CSV: recording_id,label")
    parser.add_argument("--velocities", action="store_true", help="JointState velocities too")
    parser.add_argument("--cut-topic", help="cut a bag into recordings at this topic's messages")
    parser.add_argument(
        "--max-gap",
        type=float,
        default=ROS_MAX_GAP_SECONDS,
        help=f"seconds a channel may be missing, interpolated (default {ROS_MAX_GAP_SECONDS})",
    )
    args = parser.parse_args(argv)
    if not args.topic:
        parser.error("--topic is needed: the topic to read, e.g. --topic /joint_states")
    return run_import(
        lambda: import_ros_bags(
            args.bags,
            args.out,
            topic=args.topic,
            labels=args.labels,
            velocities=args.velocities,
            cut_topic=args.cut_topic,
            max_gap_s=args.max_gap,
            warn=warn_on_stderr,
        ),
        args.out,
    )


if __name__ == "__main__":
    sys.exit(main())
