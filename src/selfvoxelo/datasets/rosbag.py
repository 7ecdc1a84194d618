"""ROS1 (`.bag`) and ROS2 (folder with `metadata.yaml`) bags of `sensor_msgs/PointCloud2`, read with
`rosbags`. The topic is given or, when the bag holds exactly one PointCloud2 topic, found.
Messages are fetched one at a time by timestamp, so a bag is never read whole."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import DataError
from ..extras import require
from .point_files import INTENSITY_NAMES, stack_fields
from .sequence import LidarSequence

POINTCLOUD2 = ("sensor_msgs/msg/PointCloud2", "sensor_msgs/PointCloud2")
# sensor_msgs/PointField datatypes
_FIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def is_bag(path: Path) -> bool:
    return (path.is_file() and path.suffix in (".bag", ".mcap", ".db3")) or (path / "metadata.yaml").is_file()


def pointcloud2_to_array(msg, source: str) -> np.ndarray:
    """[N, 4] float32 from a PointCloud2 message (x, y, z and intensity where present)."""
    names, formats, offsets = [], [], []
    for field in msg.fields:
        if field.datatype not in _FIELD_TYPES:
            raise DataError(source, f"PointCloud2 field {field.name!r} has unknown datatype {field.datatype}")
        names.append(field.name)
        formats.append((">" if msg.is_bigendian else "<") + _FIELD_TYPES[field.datatype])
        offsets.append(field.offset)
    if not {"x", "y", "z"} <= set(names):
        raise DataError(source, f"PointCloud2 has no x, y, z fields (fields: {', '.join(names)})")
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": msg.point_step})
    count = msg.width * msg.height
    raw = np.frombuffer(np.asarray(msg.data, dtype=np.uint8).tobytes(), dtype=np.uint8)
    if msg.height > 1 and msg.row_step != msg.width * msg.point_step:
        raw = raw.reshape(msg.height, msg.row_step)[:, : msg.width * msg.point_step].reshape(-1)
    if raw.size < count * msg.point_step:
        raise DataError(source, f"PointCloud2 data holds {raw.size} bytes, expected {count * msg.point_step}")
    points = np.frombuffer(raw[: count * msg.point_step].tobytes(), dtype=dtype, count=count)
    intensity = next((points[n] for n in INTENSITY_NAMES if n in names), None)
    return stack_fields(points["x"], points["y"], points["z"], intensity)


class RosBag(LidarSequence):
    def __init__(self, path: str | Path, topic: str | None = None):
        require("rosbags", "bags", f"{path}: reading a ROS bag")
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        self.path = Path(path)
        self.name = self.path.stem
        try:
            self._reader = AnyReader([self.path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            self._reader.open()
        except Exception as exc:
            raise DataError(self.path, f"unreadable bag ({type(exc).__name__}: {str(exc)[:80]})") from None
        clouds = sorted({c.topic for c in self._reader.connections if c.msgtype in POINTCLOUD2})
        if topic is None:
            if len(clouds) != 1:
                found = ", ".join(clouds) or "none"
                raise DataError(self.path, f"pass --topic: the bag holds {len(clouds)} PointCloud2 topics ({found})")
            topic = clouds[0]
        elif topic not in clouds:
            raise DataError(
                self.path, f"no PointCloud2 topic {topic!r} (PointCloud2 topics: {', '.join(clouds) or 'none'})"
            )
        self.topic = topic
        self._connections = [c for c in self._reader.connections if c.topic == topic]
        # One pass over the index (not the payloads) for the bag timestamps of every message.
        self._stamps = np.array([t for _, t, _ in self._index()], dtype=np.int64)
        if len(self._stamps) == 0:
            raise DataError(self.path, f"topic {topic} holds no messages")
        self.timestamps = self._stamps.astype(np.float64) * 1e-9
        self.poses = None

    def _index(self):
        return self._reader.messages(connections=self._connections)

    def __len__(self) -> int:
        return len(self._stamps)

    def _read(self, index: int) -> np.ndarray:
        stamp = int(self._stamps[index])
        # Several messages can share one bag timestamp: take the k-th of that stamp.
        rank = int(index - np.searchsorted(self._stamps, stamp))
        for k, (connection, _, raw) in enumerate(
            self._reader.messages(connections=self._connections, start=stamp, stop=stamp + 1)
        ):
            if k == rank:
                return pointcloud2_to_array(self._reader.deserialize(raw, connection.msgtype), self._source(index))
        raise DataError(self.path, f"message {index} of {self.topic} vanished while reading")

    def _source(self, index: int) -> str:
        return f"{self.path}[{self.topic} #{index}]"

    def close(self) -> None:
        self._reader.close()

    def __del__(self):
        try:
            self._reader.close()
        except Exception:
            pass
