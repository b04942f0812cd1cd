"""Writing a bag the way rosbag2 does: DIR/metadata.yaml and DIR/<name>_0.mcap with the ros2 profile.

Conventions taken from rosbag2_storage_mcap (mcap_storage.cpp) and
rosbag2_storage (yaml.hpp, qos.cpp): MCAP header profile `ros2`; one schema
per type, named "pkg/msg/Type", encoding `ros2msg`; one channel per topic,
message encoding `cdr`, metadata `offered_qos_profiles` (YAML string) and
`topic_type_hash` (RIHS01); at close a Metadata record `rosbag2` holding the
bag information as `serialized_metadata`, and the same information under
`rosbag2_bagfile_information` in metadata.yaml (version 9).

Chunks are written compressed with every index and the summary, so the file
is complete for indexed readers; `flush()` ends the chunk in progress, which
bounds what a killed writer loses to what arrived since the last flush.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO, Literal

import yaml
from mcap.data_stream import RecordBuilder
from mcap.exceptions import UnsupportedCompressionError
from mcap.records import Channel, Schema
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, IndexType, Writer

from ._errors import BagError
from ._schema import load_schema

__all__ = ["BagWriter", "METADATA_FILE", "METADATA_VERSION"]

METADATA_FILE = "metadata.yaml"
METADATA_VERSION = 9  # rosbag2 metadata version of Jazzy and Kilted (QoS policies as strings)
MESSAGE_ENCODING = "cdr"
SCHEMA_ENCODING = "ros2msg"
PROFILE = "ros2"
# The lab pins the Kilted wheels (requirements.txt) and its environment does not export ROS_DISTRO.
DEFAULT_ROS_DISTRO = "kilted"

_COMPRESSION = {"lz4": CompressionType.LZ4, "zstd": CompressionType.ZSTD, "none": CompressionType.NONE}
Compression = Literal["lz4", "zstd", "none"]


@dataclass
class _Topic:
    type_name: str
    channel_id: int
    offered_qos_yaml: str
    type_hash: str
    message_count: int = 0


class BagWriter:
    """A rosbag2-layout MCAP bag being written; a context manager that closes (finalizes) the bag on exit.

    `bag_dir` must not exist or be empty; the MCAP file is `<bag_dir>/<bag_dir name>_0.mcap`.
    """

    def __init__(self, bag_dir: str | os.PathLike[str], *, chunk_size: int = 1024 * 1024,
                 compression: Compression = "lz4", ros_distro: str | None = None) -> None:
        self.path = Path(bag_dir)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f"{self.path}: exists and is not an empty directory; a bag needs a new directory")
        if compression not in _COMPRESSION:
            raise BagError(f"compression {compression!r} is not one of {sorted(_COMPRESSION)}")
        self.path.mkdir(parents=True, exist_ok=True)
        self.mcap_path = self.path / f"{self.path.name}_0.mcap"
        self.ros_distro = ros_distro if ros_distro is not None else os.environ.get("ROS_DISTRO", DEFAULT_ROS_DISTRO)
        self.custom_data: dict[str, str] = {}  # rosbag2's free-form custom_data, written at close
        self._topics: dict[str, _Topic] = {}
        self._schema_ids: dict[str, int] = {}
        self._start_ns: int | None = None
        self._end_ns: int | None = None
        self._closed = False
        self._file: BinaryIO = open(self.mcap_path, "wb")
        try:
            # Every option explicit: the library's defaults (zstd, which needs an extra package; an attachment
            # index group that stays empty, which `mcap doctor` rejects as a summary offset without group) fail.
            self._mcap = Writer(self._file, chunk_size=chunk_size, compression=_COMPRESSION[compression],
                                index_types=IndexType.CHUNK | IndexType.MESSAGE | IndexType.METADATA, repeat_channels=True, repeat_schemas=True,
                                use_chunking=True, use_statistics=True, use_summary_offsets=True,
                                enable_crcs=True,
                                # the data-section CRC would not cover the records add_topic writes itself
                                enable_data_crcs=False)
            self._mcap.start(profile=PROFILE, library=f"iq_relay.bag; {LIBRARY_IDENTIFIER}")
        except UnsupportedCompressionError as exc:
            self._file.close()
            raise BagError(f"{self.mcap_path}: {exc}; choose another compression") from exc
        self._file.flush()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()  # also after an error: what was written stays readable by indexed readers

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def message_counts(self) -> dict[str, int]:
        return {topic: t.message_count for topic, t in self._topics.items()}

    def add_topic(self, topic: str, type_name: str, offered_qos_yaml: str = "") -> None:
        """Register a topic: its schema (once per type) and its channel. Raises UnknownMessageTypeError."""
        self._check_open()
        schema = load_schema(type_name)
        known = self._topics.get(topic)
        if known is not None:
            if known.type_name != schema.type_name:
                raise BagError(f"topic {topic} is recorded as {known.type_name}, cannot add it as {type_name}")
            return
        # The library keeps schema and channel records only in the chunk in progress, and drops that chunk if
        # no message follows (a topic that stays silent, like trips in a security case): the records would be
        # in the summary alone, which `mcap doctor` rejects and a streaming reader of a truncated file never
        # reaches. So each is also written to the data section at once (identical duplicates are allowed).
        described = RecordBuilder()
        schema_id = self._schema_ids.get(schema.type_name)
        if schema_id is None:
            data = schema.text.encode("utf-8")
            schema_id = self._mcap.register_schema(schema.type_name, SCHEMA_ENCODING, data)
            self._schema_ids[schema.type_name] = schema_id
            Schema(id=schema_id, name=schema.type_name, encoding=SCHEMA_ENCODING, data=data).write(described)
        metadata = {"offered_qos_profiles": offered_qos_yaml, "topic_type_hash": schema.type_hash}
        channel_id = self._mcap.register_channel(topic, MESSAGE_ENCODING, schema_id, metadata)
        Channel(id=channel_id, topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=schema_id,
                metadata=metadata).write(described)
        self._file.write(described.end())
        self._topics[topic] = _Topic(schema.type_name, channel_id, offered_qos_yaml, schema.type_hash)

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Append one serialized (CDR) message of a registered topic."""
        self._check_open()
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f"topic {topic} was not added to the bag {self.path}; add_topic() it first")
        # MCAP asks the recorder for a per-channel counter when the publisher assigns none.
        self._mcap.add_message(entry.channel_id, log_time=log_time_ns, data=data,
                               publish_time=publish_time_ns, sequence=entry.message_count)
        entry.message_count += 1
        self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns, log_time_ns)
        self._end_ns = log_time_ns if self._end_ns is None else max(self._end_ns, log_time_ns)

    def flush(self) -> None:
        """End the chunk in progress and hand everything to the OS: a killed process loses nothing before this."""
        self._check_open()
        self._mcap.flush()

    def close(self) -> None:
        """Write the summary, the `rosbag2` metadata record and metadata.yaml. Idempotent."""
        if self._closed:
            return
        self._closed = True
        info = self.bag_information()
        try:
            self._mcap.add_metadata("rosbag2", {"serialized_metadata": yaml.safe_dump(info, sort_keys=False)})
            self._mcap.finish()
        finally:
            self._file.close()
        staging = self.path / f".{METADATA_FILE}.partial"
        staging.write_text(yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False), encoding="utf-8")
        staging.replace(self.path / METADATA_FILE)  # a reader never sees half a metadata.yaml

    def bag_information(self) -> dict[str, Any]:
        """The rosbag2_bagfile_information mapping (rosbag2_storage yaml.hpp, version 9) of what is written so far."""
        start_ns = self._start_ns or 0
        duration_ns = (self._end_ns or 0) - start_ns
        count = sum(t.message_count for t in self._topics.values())
        topics = [{"topic_metadata": {"name": name, "type": t.type_name, "serialization_format": MESSAGE_ENCODING,
                                      "offered_qos_profiles": yaml.safe_load(t.offered_qos_yaml) or [],
                                      "type_description_hash": t.type_hash},
                   "message_count": t.message_count}
                  for name, t in self._topics.items()]
        return {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration_ns},
            "starting_time": {"nanoseconds_since_epoch": start_ns},
            "message_count": count,
            "topics_with_message_count": topics,
            "compression_format": "",  # rosbag2's file/message compression; MCAP chunks are compressed inside
            "compression_mode": "",
            "relative_file_paths": [self.mcap_path.name],
            "files": [{"path": self.mcap_path.name, "starting_time": {"nanoseconds_since_epoch": start_ns},
                       "duration": {"nanoseconds": duration_ns}, "message_count": count}],
            "custom_data": dict(self.custom_data),
            "ros_distro": self.ros_distro,
        }

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f"the bag {self.path} is closed")
