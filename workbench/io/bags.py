"""Read the transforms of a ROS bag: ``tf2_msgs/TFMessage`` on ``/tf`` and ``/tf_static``.

A ROS 1 recording is one ``.bag`` file, a ROS 2 recording a folder (``metadata.yaml`` with sqlite3
or mcap storage); both are read with ``rosbags`` (pure Python, no ROS install). Bags that embed
their message definitions are read with them; for the others the type store of their ROS version
is used, with ``tf2_msgs/msg/TFMessage`` registered where the store lacks it (ROS 1 noetic's).
``tf_typestore`` is also what ``workbench.io.bag_writing`` serialises with.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from workbench.io.files import require_regular_file

TF_TOPIC = "/tf"
TF_STATIC_TOPIC = "/tf_static"
TF_MSGTYPE = "tf2_msgs/msg/TFMessage"
_TF_MSGDEF = "geometry_msgs/TransformStamped[] transforms"


class BagContentError(ValueError):
    """A bag that reads but does not hold what an import needs (its message says what)."""


@dataclass(frozen=True)
class LinkSamples:
    """The transforms published for one link ``parent -> child`` of the tree, in arrival order.

    Attributes
    ----------
    parent, child : str
        ``header.frame_id`` and ``child_frame_id`` (a leading ``/`` of ROS 1 names removed).
    stamps : (n,) int64 array
        ``header.stamp`` in nanoseconds.
    translations : (n, 3) array
        Position of ``child`` in ``parent``, metres.
    quaternions : (n, 4) array
        Rotation of ``child`` in ``parent``, ``(x, y, z, w)`` as ROS and scipy order them.
    static : bool
        Published on ``/tf_static`` only.
    """

    parent: str
    child: str
    stamps: np.ndarray
    translations: np.ndarray
    quaternions: np.ndarray
    static: bool


def is_ros1_bag(path: Path) -> bool:
    """Whether ``path`` names a ROS 1 bag (a ``.bag`` file; a ROS 2 bag is a folder)."""
    return Path(path).suffix == ".bag"


def tf_typestore(ros1: bool) -> Typestore:
    """The type store for ``tf2_msgs/msg/TFMessage`` bags: ROS 1 noetic (with ``tf2_msgs``
    registered, which it lacks) or ROS 2 humble."""
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    if TF_MSGTYPE not in store.fielddefs:
        store.register(get_types_from_msg(_TF_MSGDEF, TF_MSGTYPE))
    return store


def read_transforms(path: str | Path) -> list[LinkSamples]:
    """Every transform on ``/tf`` and ``/tf_static`` in the bag at ``path``, grouped by link.

    Returns
    -------
    list of LinkSamples
        One per ``(parent, child)`` pair; a child published on both topics by the same parent
        is one dynamic link.

    Raises
    ------
    ValueError
        The bag cannot be read, or holds no transforms.
    """
    path = Path(path)
    if not path.exists():
        raise ValueError(f"bag {path}: no such file or folder")
    if is_ros1_bag(path):
        require_regular_file(path, f"bag {path}")  # a FIFO or a device would never end
    elif not path.is_dir():
        raise ValueError(f"bag {path}: a ROS 1 bag is a .bag file and a ROS 2 bag a folder; this is neither")
    try:
        rows = _read_rows(path)
    except BagContentError:
        raise
    except Exception as error:  # rosbags, sqlite3, mcap and struct raise many kinds on a bad file
        raise ValueError(
            f"bag {path}: cannot be read as a ROS 1 .bag file or a ROS 2 bag folder "
            f"({type(error).__name__}: {error})"
        ) from None
    if not rows:
        raise ValueError(f"bag {path}: has no transforms on {TF_TOPIC} or {TF_STATIC_TOPIC}")
    return _links(rows)


def _read_rows(path: Path) -> dict[tuple[str, str], list[tuple]]:
    """``(parent, child) -> [(stamp_ns, static, tx, ty, tz, qx, qy, qz, qw), ...]``."""
    rows: dict[tuple[str, str], list[tuple]] = defaultdict(list)
    with AnyReader([path], default_typestore=tf_typestore(is_ros1_bag(path))) as reader:
        connections = [c for c in reader.connections if c.topic in (TF_TOPIC, TF_STATIC_TOPIC)]
        wrong = sorted({c.msgtype for c in connections} - {TF_MSGTYPE})
        if wrong:
            raise BagContentError(f"bag {path}: {TF_TOPIC} carries {wrong}, expected {TF_MSGTYPE}")
        if not connections:  # (messages() with no connections would read every topic)
            return rows
        for connection, _, raw in reader.messages(connections=connections):
            static = connection.topic == TF_STATIC_TOPIC
            for tf in reader.deserialize(raw, connection.msgtype).transforms:
                stamp, t, q = tf.header.stamp, tf.transform.translation, tf.transform.rotation
                key = (tf.header.frame_id.lstrip("/"), tf.child_frame_id.lstrip("/"))
                rows[key].append(
                    (stamp.sec * 1_000_000_000 + stamp.nanosec, static, t.x, t.y, t.z, q.x, q.y, q.z, q.w)
                )
    return rows


def _links(rows: dict[tuple[str, str], list[tuple]]) -> list[LinkSamples]:
    links = []
    for (parent, child), samples in sorted(rows.items()):
        stamps = np.array([s[0] for s in samples], dtype=np.int64)
        values = np.array([s[2:] for s in samples], dtype=float).reshape(-1, 7)
        static = all(s[1] for s in samples)
        links.append(LinkSamples(parent, child, stamps, values[:, :3], values[:, 3:], static))
    return links
