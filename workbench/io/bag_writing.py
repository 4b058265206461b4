"""Write transform streams as a ROS 1 ``.bag`` file or a ROS 2 bag folder (sqlite3 or mcap), with
``rosbags``' writers: what ``workbench demos --task pick-place-3d`` records and the tests read."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2

from workbench.io.bags import TF_MSGTYPE, TF_STATIC_TOPIC, TF_TOPIC, tf_typestore

BAG_FORMATS = ("ros2-sqlite3", "ros2-mcap", "ros1")
"""``ros2-*``: a ROS 2 bag folder with that storage; ``ros1``: a ROS 1 ``.bag`` file."""


@dataclass(frozen=True)
class TFStream:
    """The transforms of one link published on one topic.

    Attributes
    ----------
    topic : ``"/tf"`` or ``"/tf_static"``
    parent, child : str
    stamps : (n,) int array, ``header.stamp`` (and the bag's record time) in nanoseconds
    translations : (n, 3) array, metres;  quaternions : (n, 4) array, ``(x, y, z, w)``
    """

    topic: str
    parent: str
    child: str
    stamps: np.ndarray
    translations: np.ndarray
    quaternions: np.ndarray


def write_tf_bag(path: str | Path, streams: Sequence[TFStream], fmt: str = "ros2-sqlite3") -> Path:
    """Write ``streams`` to a new bag at ``path``; transforms of one topic with the same stamp
    go in one ``tf2_msgs/msg/TFMessage``.

    Parameters
    ----------
    path : a ``.bag`` file for ``fmt="ros1"``, else a folder; must not exist
    streams : sequence of TFStream
    fmt : one of ``BAG_FORMATS``

    Returns
    -------
    Path of the bag.
    """
    path = Path(path)
    if fmt not in BAG_FORMATS:
        raise ValueError(f"bag format {fmt!r} is unknown; use one of {', '.join(BAG_FORMATS)}")
    if (fmt == "ros1") != (path.suffix == ".bag"):
        raise ValueError(f"bag {path}: a ROS 1 bag is a .bag file and a ROS 2 bag a folder without it")
    if path.exists():
        raise ValueError(f"bag {path} exists already; remove it or choose another path")
    ros1 = fmt == "ros1"
    store = tf_typestore(ros1)
    messages = _messages(streams, store, ros1)
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    if ros1:
        writer = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if fmt == "ros2-mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
    with writer:
        connections = {}
        for topic in sorted({topic for topic, _, _ in messages}):
            extra = {"latching": 1} if ros1 and topic == TF_STATIC_TOPIC else {}
            connections[topic] = writer.add_connection(topic, TF_MSGTYPE, typestore=store, **extra)
        for topic, stamp, message in messages:
            writer.write(connections[topic], stamp, serialize(message, TF_MSGTYPE))
    return path


def _messages(streams: Sequence[TFStream], store, ros1: bool) -> list[tuple[str, int, object]]:
    """``(topic, stamp_ns, TFMessage)`` in time order, one message per topic and stamp."""
    types = store.types
    grouped: dict[tuple[int, str], list] = {}
    for stream in streams:
        if stream.topic not in (TF_TOPIC, TF_STATIC_TOPIC):
            raise ValueError(f"stream {stream.parent} -> {stream.child}: topic {stream.topic!r} is not tf")
        for stamp, p, q in zip(stream.stamps, stream.translations, stream.quaternions, strict=True):
            stamp = int(stamp)
            sec, nanosec = divmod(stamp, 1_000_000_000)
            time = types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec)
            header_fields = {"seq": 0} if ros1 else {}
            transform = types["geometry_msgs/msg/TransformStamped"](
                header=types["std_msgs/msg/Header"](stamp=time, frame_id=stream.parent, **header_fields),
                child_frame_id=stream.child,
                transform=types["geometry_msgs/msg/Transform"](
                    translation=types["geometry_msgs/msg/Vector3"](*map(float, p)),
                    rotation=types["geometry_msgs/msg/Quaternion"](*map(float, q)),
                ),
            )
            grouped.setdefault((stamp, stream.topic), []).append(transform)
    tf_message = types[TF_MSGTYPE]
    return [(topic, stamp, tf_message(transforms=items)) for (stamp, topic), items in sorted(grouped.items())]
