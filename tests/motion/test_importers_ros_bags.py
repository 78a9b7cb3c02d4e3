"""The ROS bag importer on bags written with ``rosbags``' own writers: rosbag2 in SQLite and in
MCAP, and ROS 1; joint states whose joints reorder and drop out, poses, header stamps that differ
from the receive times, a cut topic, and bags that are broken or missing."""

from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag1 import Writer as Ros1Writer
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Ros2Writer
from rosbags.typesys import Stores, get_typestore

from motion.data.capture import CaptureError
from motion.importers import ros_bags
from motion.models.datasets import load_dataset

ROS2 = get_typestore(Stores.ROS2_HUMBLE)
ROS1 = get_typestore(Stores.ROS1_NOETIC)


def _stamp(store, seconds):
    time = store.types["builtin_interfaces/msg/Time"]
    return time(sec=int(seconds), nanosec=int(round((seconds % 1) * 1e9)))


def _header(store, seconds):
    header = store.types["std_msgs/msg/Header"]
    if store is ROS1:
        return header(seq=0, stamp=_stamp(store, seconds), frame_id="base")
    return header(stamp=_stamp(store, seconds), frame_id="base")


def joint_state(store, seconds, names, positions, velocities=()):
    return store.types[ros_bags.JOINT_STATE](
        header=_header(store, seconds),
        name=list(names),
        position=np.array(positions, dtype=float),
        velocity=np.array(velocities, dtype=float),
        effort=np.array([], dtype=float),
    )


def pose(store, seconds, position, quaternion):
    types = store.types
    return types[ros_bags.POSE_STAMPED](
        header=_header(store, seconds),
        pose=types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](*position),
            orientation=types["geometry_msgs/msg/Quaternion"](*quaternion),
        ),
    )


def write_bag(path, messages, *, ros1=False, storage=StoragePlugin.SQLITE3):
    """A bag of ``messages``: (topic, receive time in s, message) in any order."""
    store = ROS1 if ros1 else ROS2
    writer = Ros1Writer(path) if ros1 else Ros2Writer(path, version=9, storage_plugin=storage)
    with writer:
        connections = {}
        for topic, received, message in sorted(messages, key=lambda m: m[1]):
            if topic not in connections:
                connections[topic] = writer.add_connection(
                    topic, message.__msgtype__, typestore=store
                )
            serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
            writer.write(
                connections[topic], int(received * 1e9), serialize(message, message.__msgtype__)
            )
    return Path(path)


def arm_messages(store, n=50, rate=50.0, t0=1000.0, delay=0.3):
    """Joint states of a two-joint arm: header stamps at ``rate`` from ``t0``, received
    ``delay`` s later with jitter; the joints' order flips every other message."""
    rng = np.random.default_rng(0)
    messages = []
    for k in range(n):
        t = t0 + k / rate
        shoulder, elbow = np.sin(k / n * np.pi), k / n
        names, values = (["shoulder", "elbow"], [shoulder, elbow])
        if k % 2:
            names, values = names[::-1], values[::-1]
        received = t + delay + rng.uniform(0, 0.02)
        messages.append(("/joint_states", received, joint_state(store, t, names, values)))
    return messages


@pytest.mark.parametrize(
    "kind", ["sqlite3", "mcap", "ros1"], ids=["rosbag2-sqlite", "rosbag2-mcap", "ros1"]
)
def test_joint_states_by_name_and_header_times_in_every_bag_format(tmp_path, kind):
    ros1 = kind == "ros1"
    store = ROS1 if ros1 else ROS2
    storage = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
    bag = write_bag(
        tmp_path / ("arm.bag" if ros1 else "arm"), arm_messages(store), ros1=ros1, storage=storage
    )
    assert ros_bags.import_ros_bags([bag], tmp_path / "out", topic="/joint_states") == 1
    data = load_dataset(tmp_path / "out")
    assert data.channels == ("shoulder", "elbow")
    recording = data.recording("arm")
    np.testing.assert_allclose(recording.times, np.arange(50) / 50.0, atol=1e-6)  # the stamps
    k = np.arange(50)
    np.testing.assert_allclose(recording.values[:, 0], np.sin(k / 50 * np.pi), atol=1e-6)
    np.testing.assert_allclose(recording.values[:, 1], k / 50, atol=1e-6)


def test_a_joint_missing_briefly_is_interpolated_and_one_missing_long_is_left_out(tmp_path):
    messages = []
    for k in range(100):
        t = k / 100
        names, values = ["a", "b", "c"], [k, 2 * k, 3 * k]
        if 40 <= k < 45:  # 'b' missing 0.05 s
            names, values = ["a", "c"], [k, 3 * k]
        if k >= 60:  # 'c' gone for the last 0.4 s
            names, values = names[:2], values[:2]
        messages.append(("/joint_states", t, joint_state(ROS2, t + 5, names, values, values)))
    bag = write_bag(tmp_path / "run", messages)
    warnings = []
    ros_bags.import_ros_bags(
        [bag], tmp_path / "out", topic="/joint_states", velocities=True, warn=warnings.append
    )
    data = load_dataset(tmp_path / "out")
    assert data.channels == ("a", "b", "a_velocity", "b_velocity")
    assert len(warnings) == 2 and all("'c" in w and "left out" in w for w in warnings)
    np.testing.assert_allclose(data.recording("run").values[:, 1], 2 * np.arange(100), atol=1e-6)


def test_poses_keep_the_quaternion_sign_continuous_and_cut_at_a_marker_topic(tmp_path):
    string = ROS2.types["std_msgs/msg/String"]
    messages = []
    for k in range(60):
        t = k / 30
        angle = k / 60 * np.pi / 2
        q = np.array([0, 0, np.sin(angle / 2), np.cos(angle / 2)])
        if k % 3 == 0:
            q = -q  # the same orientation, the other sign
        messages.append(("/ee_pose", t, pose(ROS2, t, (k, 0, 1), q)))
    for start in (0.0, 0.69, 1.39):  # three demonstrations, cut between two poses
        messages.append(("/demo", start, string(data="start")))
    bag = write_bag(tmp_path / "demos", messages)
    labels = tmp_path / "labels.csv"
    labels.write_text("recording_id,label\ndemos_001,a\ndemos_002,b\ndemos_003,a\n")
    count = ros_bags.import_ros_bags(
        [bag], tmp_path / "out", topic="/ee_pose", cut_topic="/demo", labels=labels
    )
    assert count == 3
    data = load_dataset(tmp_path / "out")
    assert data.presegmented and data.channels == ros_bags.POSE_CHANNELS
    pieces = [data.recording(f"demos_{k:03d}") for k in (1, 2, 3)]
    assert [p.n_frames for p in pieces] == [21, 21, 18]
    assert all(p.times[0] == 0 for p in pieces)
    np.testing.assert_allclose(pieces[1].values[0, 0], 21)
    q = np.concatenate([p.values[:, 3:] for p in pieces])
    assert (np.einsum("ij,ij->i", q[1:], q[:-1]) > 0).all()  # no sign flips left
    assert (q[:, 3] > 0).all()


def test_the_stretch_before_the_first_cut_is_000_and_demonstration_1_is_001(tmp_path):
    """Issue 49: the stretch before the first cut was `_001`, so demonstration 1 was `_002`."""
    string = ROS2.types["std_msgs/msg/String"]
    messages = [
        ("/ee_pose", k / 30, pose(ROS2, k / 30, (k, 0, 1), (0, 0, 0, 1))) for k in range(60)
    ]
    for start in (0.5, 1.2):
        messages.append(("/demo", start, string(data="start")))
    bag = write_bag(tmp_path / "demos", messages)
    ros_bags.import_ros_bags([bag], tmp_path / "out", topic="/ee_pose", cut_topic="/demo")
    data = load_dataset(tmp_path / "out")
    ids = [r.recording_id for r in data.recordings]
    assert ids == ["demos_000", "demos_001", "demos_002"]
    assert data.recording("demos_001").values[0, 0] == 15  # the first pose after the cut at 0.5 s


def test_a_cut_topic_on_another_clock_is_refused_naming_both(tmp_path):
    """Header stamps in simulated time (from 0 s) and a cut topic without stamps (its receive
    times, 1.7e9 s): every cut outside the recording, which gave one piece silently."""
    string = ROS2.types["std_msgs/msg/String"]
    wall = 1.7e9
    messages = [
        ("/joint_states", wall + k / 50, joint_state(ROS2, 1 + k / 50, ["a"], [k]))
        for k in range(50)
    ]
    messages.append(("/demo", wall + 0.5, string(data="start")))
    bag = write_bag(tmp_path / "sim", messages)
    with pytest.raises(
        CaptureError,
        match=r"cut topic '/demo'.*\(receive times\).*\(header stamps\): not one clock",
    ):
        ros_bags.import_ros_bags([bag], tmp_path / "out", topic="/joint_states", cut_topic="/demo")
    assert not (tmp_path / "out").exists()


def test_zero_header_stamps_at_the_start_use_the_receive_times_with_a_count(tmp_path):
    """Issue 49: the first messages' stamps were 0, the recording spanned 0 .. 1.7e9 s, and
    dmp_models asked for 633 GiB."""
    wall = 1.7e9
    messages = [
        (
            "/joint_states",
            wall + k / 50,
            joint_state(ROS2, 0.0 if k < 3 else wall + k / 50, ["a"], [np.sin(k / 9)]),
        )
        for k in range(50)
    ]
    bag = write_bag(tmp_path / "arm", messages)
    said = []
    ros_bags.import_ros_bags([bag], tmp_path / "out", topic="/joint_states", warn=said.append)
    recording = load_dataset(tmp_path / "out").recording("arm")
    assert recording.times[-1] == pytest.approx(49 / 50, abs=1e-6)
    assert any("3 of 50 header stamp(s) on '/joint_states' are zero" in w for w in said)


def test_stamps_of_different_clocks_are_refused(tmp_path):
    stamps = [1.0 + k / 50 for k in range(25)] + [1.7e9 + k / 50 for k in range(25)]
    messages = [
        ("/joint_states", 100 + k / 50, joint_state(ROS2, t, ["a"], [k]))
        for k, t in enumerate(stamps)
    ]
    bag = write_bag(tmp_path / "mixed", messages)
    with pytest.raises(CaptureError, match="stamps from different clocks"):
        ros_bags.import_ros_bags([bag], tmp_path / "out", topic="/joint_states")


def test_bad_bags_are_one_line_naming_the_bag_and_write_nothing(tmp_path, capsys):
    good = write_bag(tmp_path / "good", arm_messages(ROS2))
    not_a_bag = tmp_path / "notes.bag"
    not_a_bag.write_text("not a bag")
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed")
    out = tmp_path / "out"
    cases = [
        ([good, tmp_path / "missing"], "missing: no such bag"),
        ([good, not_a_bag], "notes.bag: not a readable ROS bag"),
        ([good, broken], "broken: not a readable ROS bag"),
        ([good], "no topic '/tf'"),
    ]
    for bags, message in cases:
        topic = "/tf" if "tf" in message else "/joint_states"
        code = ros_bags.main([str(out), *map(str, bags), "--topic", topic])
        err = capsys.readouterr().err
        assert code == 1 and err.count("\n") == 1 and message in err, err
        assert not out.exists()
    code = ros_bags.main([str(out), str(good), "--topic", "/joint_states", "--max-gap", "inf"])
    err = capsys.readouterr().err
    assert code == 1 and err.count("\n") == 1 and "--max-gap must be a finite number" in err
    with pytest.raises(CaptureError, match="supported: sensor_msgs/msg/JointState"):
        string = ROS2.types["std_msgs/msg/String"]
        bag = write_bag(tmp_path / "text", [("/say", t, string(data="hi")) for t in (0, 1)])
        ros_bags.import_ros_bags([bag], out, topic="/say")
