"""``import_bags`` refuses bad input with a ``ValueError`` that names the problem."""

from __future__ import annotations

import re

import numpy as np
import pytest

from workbench.io import import_bags
from workbench.io.bag_writing import TFStream, write_tf_bag
from workbench.tasks import pick_place as pp

PRESENT = "base, box, camera, cup, tool, world"


@pytest.fixture(scope="module")
def recording():
    return pp.generate(1, seed=5)[0]


@pytest.fixture(scope="module")
def bag(recording, tmp_path_factory):
    return pp.write_recordings(tmp_path_factory.mktemp("good"), [recording], "ros2-sqlite3")[0]


def _write(tmp_path, streams, name="bag", fmt="ros2-sqlite3"):
    return write_tf_bag(tmp_path / (name + (".bag" if fmt == "ros1" else "")), streams, fmt)


def _without(recording, parent, child):
    return [s for s in recording.streams if (s.parent, s.child) != (parent, child)]


def test_a_tool_or_world_not_in_the_tree_is_named_with_the_frames_present(bag):
    message = f"tool 'tol' is not in the transform tree; frames present: {PRESENT}"
    with pytest.raises(ValueError, match=re.escape(message)):
        import_bags([bag], tool="tol", frames=pp.FRAMES)
    message = f"world frame 'map' is not in the transform tree; frames present: {PRESENT}"
    with pytest.raises(ValueError, match=re.escape(message)):
        import_bags([bag], tool="tool", frames=pp.FRAMES, world="map")


def test_a_frame_never_seen_in_any_bag(bag):
    message = f"frame 'mug' is never seen in any bag; frames present: {PRESENT}"
    with pytest.raises(ValueError, match=re.escape(message)):
        import_bags([bag], tool="tool", frames=("cup", "mug"))


def test_a_frame_seen_in_some_bags_only_is_unobserved_in_the_others(tmp_path, recording, bag):
    no_box = _write(tmp_path, _without(recording, "camera", "box"))
    ds = import_bags([bag, no_box], tool="tool", frames=pp.FRAMES)
    assert ds.demos[0].available[:, 2].all() and not ds.demos[1].available[:, 2].any()
    assert "box" in ds.poses[0] and "box" not in ds.poses[1]


def test_a_frame_never_observed_while_the_tool_moves(tmp_path, recording):
    early = [
        TFStream(s.topic, s.parent, s.child, s.stamps - 100 * 10**9, s.translations, s.quaternions)
        if s.child == "box" else s
        for s in recording.streams
    ]
    path = _write(tmp_path, early)
    with pytest.raises(ValueError, match="frame 'box' is never observed while the tool moves, in any bag"):
        import_bags([path], tool="tool", frames=pp.FRAMES)


def test_a_broken_tree_names_the_missing_link(tmp_path, recording):
    path = _write(tmp_path, _without(recording, "world", "camera"))
    with pytest.raises(ValueError, match=re.escape(
        "broken transform tree: 'cup' (through camera -> cup) does not connect to 'world'; the link to "
        "'camera' from 'world' or a frame below it is missing (no transform in the bag has child_frame_id "
        "'camera')"
    )):
        import_bags([path], tool="tool", frames=pp.FRAMES)
    path = _write(tmp_path, _without(recording, "world", "base"), name="no_base", fmt="ros1")
    message = "no_base.bag: broken transform tree: 'tool' (through base -> tool) does not connect to 'world'"
    with pytest.raises(ValueError, match=re.escape(message)):
        import_bags([path], tool="tool", frames=("cup",))


def test_a_frame_with_two_parents(tmp_path, recording):
    tool = next(s for s in recording.streams if s.child == "tool")
    twice = [*recording.streams, TFStream("/tf", "world", "tool", tool.stamps[:3] + 1, tool.translations[:3],
                                          tool.quaternions[:3])]
    path = _write(tmp_path, twice)
    with pytest.raises(ValueError, match="frame 'tool' has two parents, 'base' and 'world'"):
        import_bags([path], tool="tool", frames=pp.FRAMES)


def test_unreadable_bags(tmp_path, bag):
    junk = tmp_path / "junk.bag"
    junk.write_bytes(np.random.default_rng(0).bytes(4096))
    folder = tmp_path / "not_a_bag"
    folder.mkdir()
    (folder / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9}\n")
    empty = tmp_path / "empty_folder"
    empty.mkdir()
    for path in (junk, folder, empty):
        message = f"bag {path}: cannot be read as a ROS 1 .bag file or a ROS 2 bag folder ("
        with pytest.raises(ValueError, match=re.escape(message)):
            import_bags([bag, path], tool="tool", frames=pp.FRAMES)
    with pytest.raises(ValueError, match=re.escape(f"bag {tmp_path / 'missing'}: no such file or folder")):
        import_bags([tmp_path / "missing"], tool="tool", frames=pp.FRAMES)


def test_a_bag_without_transforms(tmp_path):
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    path = tmp_path / "chatter"
    store = get_typestore(Stores.ROS2_HUMBLE)
    with Writer(path, version=9) as writer:
        connection = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        message = store.types["std_msgs/msg/String"](data="hello")
        writer.write(connection, 1, store.serialize_cdr(message, "std_msgs/msg/String"))
    with pytest.raises(ValueError, match="chatter: has no transforms on /tf or /tf_static"):
        import_bags([path], tool="tool", frames=pp.FRAMES)


def test_a_step_with_no_observed_frame_asks_for_a_fixed_frame(bag):
    message = r"pick_place_00: none of the frames cup is observed at \d+ steps "
    message += r"\(the first at t = 1\.\d\d s\); add a frame that is always observed"
    with pytest.raises(ValueError, match=message):
        import_bags([bag], tool="tool", frames=("cup",))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"frames": ()}, "no task frames given"),
        ({"frames": ("cup", "cup")}, "name a frame twice"),
        ({"frames": ("tool", "cup")}, "the tool 'tool' cannot also be a task frame"),
        ({"rate": 0.0}, "rate must be a positive number of Hz, got 0.0"),
        ({"rate": float("nan")}, "rate must be a positive number of Hz"),
        ({"max_gap": -0.1}, "max_gap must be a positive number of s, got -0.1"),
    ],
)
def test_bad_arguments(bag, kwargs, message):
    arguments = {"tool": "tool", "frames": pp.FRAMES, **kwargs}
    with pytest.raises(ValueError, match=re.escape(message)):
        import_bags([bag], **arguments)


def test_no_bags_and_a_bag_given_twice(bag):
    with pytest.raises(ValueError, match="no bags given"):
        import_bags([], tool="tool", frames=pp.FRAMES)
    with pytest.raises(ValueError, match="a bag is given twice"):
        import_bags([bag, bag], tool="tool", frames=pp.FRAMES)
