"""A ROS 2 recording on disk: an MCAP file, or a rosbag2 folder of MCAP files, read message by message.

A rosbag2 folder holds ``metadata.yaml`` and its storage files; MCAP storage (the default since ROS 2 Iron)
is read here. A truncated or corrupt file ends the reading with one line naming it and how many messages it
gave (:class:`RecordingError`); with ``stop_at_damage`` the messages before the damage are kept and the
damage is reported to the caller instead (``on_bad_file=skip``: counted).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from radet.data.pcd import RadarFileError
from radet.errors import MissingExtraError

log = logging.getLogger(__name__)

__all__ = ["Recording", "RecordingError", "is_recording", "require_mcap"]


def require_mcap() -> None:
    """Raise a one-line :class:`MissingExtraError` unless the MCAP packages (the ``ros`` extra) import."""
    try:
        import mcap.reader  # noqa: F401
        import mcap_ros2.decoder  # noqa: F401
    except ImportError as error:
        raise MissingExtraError(
            f"ROS 2 recordings need the mcap packages ({error.name} is missing): pip install 'radet[ros]'"
        ) from None


class RecordingError(RadarFileError):
    """A recording, or a message of it, that cannot be used: one line naming the file, and the topic and time
    where known (a user error: predict reports it in one line, or skips it with on_bad_file=skip)."""


def is_recording(path: Path) -> bool:
    """An MCAP file, or a rosbag2 folder (``metadata.yaml``)."""
    return (path.is_file() and path.suffix.lower() == ".mcap") or (
        path.is_dir() and (path / "metadata.yaml").is_file()
    )


@dataclass(frozen=True)
class Message:
    """One decoded message: its topic, type name, log time (ns) and the decoded object."""

    topic: str
    schema: str
    log_time_ns: int
    decoded: Any


class Recording:
    """The files of a recording and the topics they hold (see the module docstring).

    Raises:
        FileNotFoundError: no such path. RecordingError: a rosbag2 folder of another storage than MCAP, a
        file that is no MCAP.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise FileNotFoundError(f"input not found: {self.path}")
        require_mcap()
        self.files = self._files()
        self.damage: str | None = None  # set when a read with stop_at_damage met a damaged file
        self.topics: dict[str, str] = {}  # topic -> type name, in the order of the files' channels
        for file in self.files:
            for topic, schema in self._channels(file).items():
                self.topics.setdefault(topic, schema)

    def _files(self) -> list[Path]:
        if self.path.is_file():
            return [self.path]
        import yaml

        metadata = self.path / "metadata.yaml"
        try:
            info = yaml.safe_load(metadata.read_text())["rosbag2_bagfile_information"]
        except Exception as error:  # noqa: BLE001 - any unreadable metadata is the same user error
            raise RecordingError(
                f"{metadata}: not a rosbag2 metadata file ({type(error).__name__})"
            ) from None
        storage = str(info.get("storage_identifier", ""))
        if storage != "mcap":
            raise RecordingError(
                f"{metadata}: storage {storage!r}; radet reads rosbag2 folders of MCAP storage (convert with "
                "`ros2 bag convert`)"
            )
        files = [self.path / name for name in info.get("relative_file_paths", [])]
        missing = [f for f in files if not f.is_file()]
        if not files or missing:
            raise RecordingError(f"{metadata}: storage file {missing[0] if missing else '(none)'} not found")
        return files

    @staticmethod
    def _reader(stream: Any) -> Any:
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        return make_reader(stream, decoder_factories=[DecoderFactory()])

    def _channels(self, file: Path) -> dict[str, str]:
        from mcap.exceptions import McapError

        with open(file, "rb") as stream:
            try:
                summary = self._reader(stream).get_summary()
            except (McapError, ValueError, EOFError, OSError, AssertionError):
                summary = None  # a damaged end: the linear read below finds the channels (and the damage)
        if summary is not None:
            channels = sorted(summary.channels.values(), key=lambda c: c.id)
            return {
                c.topic: summary.schemas[c.schema_id].name for c in channels if c.schema_id in summary.schemas
            }
        # No summary (a truncated file, or written without one): the channels as a linear read meets them.
        found: dict[str, str] = {}
        for message in self._linear(file, None, stop_at_damage=True, decode=False):
            found.setdefault(message.topic, message.schema)
        if not found and self.damage is not None:
            with open(file, "rb") as stream:
                magic = stream.read(8) == b"\x89MCAP0\r\n"
            raise RecordingError(self.damage if magic else f"{file}: not an MCAP file (no MCAP magic bytes)")
        self.damage = None  # reported when the messages are read
        return found

    def _linear(
        self, file: Path, topics: set[str] | None, stop_at_damage: bool, decode: bool = True
    ) -> Iterator[Message]:
        from mcap.reader import NonSeekingReader
        from mcap_ros2.decoder import DecoderFactory

        count = 0
        with open(file, "rb") as stream:
            reader = NonSeekingReader(stream, decoder_factories=[DecoderFactory()])
            # In the order written (a recorder writes as messages arrive): sorting by log time would read the
            # whole file before the first message, and lose every message before a damage.
            iterator = (
                reader.iter_decoded_messages(topics=topics, log_time_order=False)
                if decode
                else reader.iter_messages(topics, log_time_order=False)
            )
            try:
                for schema, channel, message, *decoded in iterator:
                    count += 1
                    yield Message(
                        channel.topic,
                        schema.name if schema is not None else "",
                        int(message.log_time),
                        decoded[0] if decoded else None,
                    )
            except Exception as error:  # noqa: BLE001 - the mcap reader raises several types on damage
                line = (
                    f"{file}: truncated or corrupt MCAP after {count} messages ({type(error).__name__}: "
                    f"{str(error).splitlines()[0] if str(error) else 'unexpected end'})"
                )
                if not stop_at_damage:
                    raise RecordingError(line) from None
                self.damage = line

    def messages(self, topics: Iterable[str], stop_at_damage: bool = False) -> Iterator[Message]:
        """The messages of ``topics``, file after file, each file in the order it was written.

        Raises:
            RecordingError: a truncated or corrupt file (unless ``stop_at_damage``: then the reading stops
            there and :attr:`damage` holds the line).
        """
        wanted = set(topics)
        self.damage = None  # this reading's
        for file in self.files:
            yield from self._linear(file, wanted, stop_at_damage)
            if self.damage is not None:
                return
