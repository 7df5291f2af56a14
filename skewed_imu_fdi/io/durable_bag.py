"""A bag that survives its recorder: written in place, on disk every flush, and recoverable.

:class:`DurableBagWriter` is what ``record`` writes through. Unlike :class:`BagWriter` (whose
bag appears only once complete, right for a derived output such as ``replay --output``), a
live recording cannot be made again, so its bag is at its path from the start:

* ``metadata.yaml`` (the topics and the counts as of the last flush) and the MCAP file;
* :meth:`DurableBagWriter.flush` (``record`` calls it every :data:`FLUSH_PERIOD` seconds)
  closes the pending chunk, so that the file ends on a complete record, and fsyncs file and
  metadata: killed at any moment (SIGKILL, power loss), the bag holds every message up to
  the last flush, and ``replay`` reads it as a truncated bag;
* a failed write (a full disk, a file-size limit) keeps everything that reached the disk (the
  bytes on disk are always a prefix of the MCAP stream) and says so in one line.

:func:`recover_bag` (``record --recover PATH``) completes such a bag, or any MCAP bag cut
short: every complete message is rewritten into a complete MCAP file with its summary and a
fresh ``metadata.yaml``, which rosbags, the ``mcap`` library and rosbag2 open. The bag is
replaced only once the recovered copy is complete.

The flush uses two internals of rosbags 0.11's MCAP writer (pinned in requirements.txt): its
pending chunk (``storage.chunk``, ``storage.close_chunk()``) and its file (``storage.bio``);
``test/test_durable_bag.py`` fails if either changes.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from io import StringIO
from pathlib import Path
from types import TracebackType

import yaml
from rosbags.interfaces import Connection, ConnectionExtRosbag2, MessageDefinitionFormat, Qos
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos

from ._base import TYPESTORE, BagError, error_line
from .reader import store_from_text
from .truncated import McapScan, is_truncated_mcap
from .writer import BagWriter

__all__ = ["FLUSH_PERIOD", "DurableBagWriter", "Recovery", "recover_bag"]

#: Seconds between flushes in ``record``: a kill loses at most this much (and what DDS had
#: not yet delivered).
FLUSH_PERIOD = 0.5
_NO_HASH = "RIHS01_" + "0" * 64


def _fsync_dir(path: Path) -> None:
    """fsync a folder (its entries) or a file, by path."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_bag(folder: Path) -> None:
    """Every file of a bag folder, then the folder itself, on disk."""
    for f in folder.iterdir():
        if f.is_file():
            _fsync_dir(f)
    _fsync_dir(folder)


#: metadata.yaml is written here, then renamed over it; a kill between the two leaves it behind
METADATA_TMP = ".metadata.yaml.tmp"


def _metadata_yaml(writer: Writer) -> str:
    """metadata.yaml of an open rosbags Writer (uncompressed MCAP), as its close() writes it,
    with the counts so far."""
    count = sum(writer.counts.values())
    start = writer.min_timestamp if count else 0
    duration = max(0, writer.max_timestamp - writer.min_timestamp) if count else 0
    assert writer.storage is not None
    name = writer.storage.path.name
    info = {
        "version": writer.version,
        "storage_identifier": "mcap",
        "relative_file_paths": [name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": c.topic,
                    "type": c.msgtype,
                    "serialization_format": c.ext.serialization_format,
                    "offered_qos_profiles": dump_qos_v9(c.ext.offered_qos_profiles),
                    "type_description_hash": c.digest,
                },
                "message_count": writer.counts[c.id],
            }
            for c in writer.connections
            if isinstance(c.ext, ConnectionExtRosbag2)
        ],
        "compression_format": "",
        "compression_mode": "",
        "files": [{
            "path": name,
            "starting_time": {"nanoseconds_since_epoch": start},
            "duration": {"nanoseconds": duration},
            "message_count": count,
        }],
        "custom_data": None,
        "ros_distro": "rosbags",
    }
    out = StringIO()
    yaml.safe_dump({"rosbag2_bagfile_information": info}, out, sort_keys=False)
    return out.getvalue()


class DurableBagWriter(BagWriter):
    """A rosbag2 MCAP bag written in place, durable at every :meth:`flush`, kept on failure.

    The same interface as :class:`BagWriter`. ``overwrite`` removes an existing bag at the
    path when the new one is opened. A write that fails (``OSError``) stops the bag: the
    error is a :class:`BagError` that says how many messages are kept and how to complete
    them; later calls raise it again.
    """

    def __init__(self, path: Path | str, overwrite: bool = False) -> None:
        super().__init__(path, overwrite)
        self.flushed = 0  # messages on disk as of the last flush
        self._failure: BagError | None = None

    def __enter__(self) -> DurableBagWriter:
        if self._writer is not None:
            raise BagError(f"bag {self.path} is already open")
        self._check_target()
        try:
            if self.overwrite and (self.path.is_symlink() or self.path.is_file()):
                self.path.unlink()
            elif self.overwrite and self.path.is_dir():
                shutil.rmtree(self.path)
            self.path.parent.mkdir(parents=True, exist_ok=True)
            writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
            writer.open()
        except Exception as err:
            raise BagError(f"cannot create bag {self.path}: {error_line(err)}") from err
        self._writer = writer
        self._connections = {}
        self._failure = None
        self.flushed = 0
        self.flush()
        _fsync_dir(self.path.parent)
        return self

    def _open_writer(self) -> Writer:
        if self._failure is not None:
            raise self._failure
        return super()._open_writer()

    def _fail(self, err: OSError) -> BagError:
        """Stop the bag after a failed write; what reached the disk stays."""
        writer, self._writer = self._writer, None
        storage = getattr(writer, "storage", None)
        if storage is not None:
            with contextlib.suppress(OSError):  # the bytes on disk stay a prefix of the stream
                storage.bio.close()
        self._failure = BagError(
            f"cannot write bag {self.path}: {err.strerror or error_line(err)}; the "
            f"{self._on_disk()} messages "
            f"on disk are kept: `record --recover {self.path}` completes the bag")
        return self._failure

    def _on_disk(self) -> int:
        """The complete messages in the bag's files now (what a recovery keeps): more than
        the last flush's, as full chunks go to disk between flushes."""
        try:
            return sum(1 for f in _storage_files(self.path) for _ in McapScan(f).messages())
        except (OSError, BagError):
            return self.flushed

    def _write(self, conn: Connection, stamp_ns: int, data: bytes | memoryview) -> None:
        try:
            super()._write(conn, stamp_ns, data)
        except OSError as err:  # a chunk filled up and could not be written
            raise self._fail(err) from err

    def flush(self) -> None:
        """Put every message so far on disk: the pending chunk, then metadata.yaml, fsynced."""
        writer = self._open_writer()
        storage = writer.storage
        try:
            if storage.chunk.msgs:  # a chunk without messages would break the MCAP spec
                storage.close_chunk()
            storage.bio.flush()
            os.fsync(storage.bio.fileno())
            meta = self.path / "metadata.yaml"
            tmp = meta.with_name(METADATA_TMP)
            with tmp.open("w", encoding="utf-8") as f:
                f.write(_metadata_yaml(writer))
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, meta)
        except OSError as err:
            raise self._fail(err) from err
        self.flushed = sum(writer.counts.values())

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> bool:
        writer, self._writer = self._writer, None
        if writer is None:
            return False
        try:
            writer.close()  # whatever stopped the recording, the bag is finished properly
            _fsync_bag(self.path)
        except OSError as err:
            self._writer = writer
            failure = self._fail(err)
            if exc_type is None:
                raise failure from err
        return False


# ---------------------------------------------------------------------------------------------
# Recovery
# ---------------------------------------------------------------------------------------------


@dataclass
class Recovery:
    """What :func:`recover_bag` did."""

    path: Path
    recovered: bool  # False: the bag was complete already, nothing was changed
    messages: dict[str, int] = field(default_factory=dict)  # topic -> messages kept
    dropped_bytes: int = 0  # the incomplete record(s) at the break

    def text(self) -> str:
        if not self.recovered:
            return f"{self.path} is complete; nothing to recover"
        detail = ", ".join(f"{t} {n}" for t, n in sorted(self.messages.items())) or "none"
        return (f"recovered {sum(self.messages.values())} messages into {self.path} "
                f"({detail}); {self.dropped_bytes} bytes of an incomplete record dropped")


def _storage_files(path: Path) -> list[Path]:
    if path.is_file():
        if path.suffix != ".mcap":
            raise BagError(f"cannot recover {path}: only MCAP bags (a folder or a .mcap file)")
        return [path]
    meta = path / "metadata.yaml"
    if meta.is_file():
        try:
            info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
            files = [path / Path(rel).name for rel in info["relative_file_paths"]]
            if info.get("storage_identifier") == "mcap" and all(f.is_file() for f in files):
                return files
        except Exception:  # a metadata.yaml cut short too: look at the files themselves
            pass
    files = sorted(path.glob("*.mcap"))
    if not files:
        raise BagError(f"cannot recover {path}: no .mcap file in it")
    return files


def _definition_hash(msgtype: str, encoding: str, text: str) -> str:
    """RIHS01 hash of a schema's definition, or of the Jazzy type, or zeros (unknown)."""
    fmt = MessageDefinitionFormat.MSG if encoding == "ros2msg" else MessageDefinitionFormat.IDL
    for store in (lambda: store_from_text(msgtype, fmt, text), lambda: TYPESTORE):
        try:
            return store().hash_rihs01(msgtype)
        except Exception:  # the next way, or no hash at all
            continue
    return _NO_HASH


def _qos(metadata: dict[str, str]) -> list[Qos]:
    text = metadata.get("offered_qos_profiles", "")
    try:
        return list(parse_qos(text)) if text.strip() else []
    except Exception:
        return []


def recover_bag(path: Path | str) -> Recovery:
    """Complete an MCAP bag cut short (a folder or a .mcap file) in place: every complete
    message kept, the summary and metadata.yaml rebuilt. A complete bag is left alone."""
    path = Path(path).absolute()
    if not path.exists():
        raise BagError(f"bag not found: {path}")
    files = _storage_files(path)
    if not any(is_truncated_mcap(f) for f in files) and _metadata_agrees(path, files):
        return Recovery(path, recovered=False)
    name = path.stem if path.is_file() else path.name
    try:
        work = Path(tempfile.mkdtemp(prefix=f".{name}.recover-", dir=path.parent))
    except OSError as err:
        raise BagError(f"cannot recover {path}: {error_line(err)}") from err
    result = Recovery(path, recovered=True)
    try:
        out = work / name
        writer = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
        writer.open()
        conns: dict[tuple[str, str, str], Connection] = {}
        for f in files:
            scan = McapScan(f)
            local: dict[int, Connection | None] = {}
            for cid, log_ns, data in scan.messages():
                if cid not in local:
                    local[cid] = _connection(writer, conns, scan, cid)
                conn = local[cid]
                if conn is None:
                    continue
                writer.write(conn, log_ns, data)
                result.messages[conn.topic] = result.messages.get(conn.topic, 0) + 1
            for cid in scan.channels.keys() - local.keys():  # topics without a message
                _connection(writer, conns, scan, cid)
            if not scan.complete:
                result.dropped_bytes += scan.size - scan.good
        writer.close()
        _fsync_bag(out)  # the copy is on disk before the original goes
        _replace(path, out, files)
        _fsync_dir(path.parent if path.is_file() else path)
    except BagError:
        raise
    except Exception as err:
        raise BagError(f"cannot recover {path}: {error_line(err)}; {path} is left as it "
                       f"was") from err
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return result


def _connection(writer: Writer, conns: dict[tuple[str, str, str], Connection],
                scan: McapScan, cid: int) -> Connection | None:
    """The recovered bag's connection for channel ``cid`` of ``scan`` (None: no schema)."""
    channel, schema = scan.channel(cid)
    if channel is None or schema is None:
        return None
    qos = _qos(channel.metadata)
    key = (channel.topic, schema.name, repr(qos))
    if key not in conns:
        text = schema.data.decode("utf-8", errors="replace")
        conns[key] = writer.add_connection(
            channel.topic, schema.name, msgdef=text,
            rihs01=channel.metadata.get("topic_type_hash")
            or _definition_hash(schema.name, schema.encoding, text),
            serialization_format=channel.message_encoding or "cdr", offered_qos_profiles=qos)
    return conns[key]


def _replace(path: Path, built: Path, files: list[Path]) -> None:
    """Put the recovered bag ``built`` (a folder) where ``path`` is: its MCAP file and
    metadata.yaml replace the bag's storage files and metadata, each rename atomic, and the
    metadata of an interrupted flush goes; any other file of the folder is left alone."""
    mcap_file = built / f"{built.name}.mcap"
    if path.is_file():
        os.replace(mcap_file, path)
        return
    target = path / mcap_file.name
    os.replace(mcap_file, target)
    os.replace(built / "metadata.yaml", path / "metadata.yaml")
    (path / METADATA_TMP).unlink(missing_ok=True)  # a flush the kill interrupted
    for f in files:  # the storage files merged into the new one
        if f.resolve() != target.resolve():
            f.unlink(missing_ok=True)


def _metadata_agrees(path: Path, files: list[Path]) -> bool:
    """Whether a bag of complete MCAP files has a metadata.yaml that says what their
    summaries say (a bare .mcap file needs none): the files and the messages per topic."""
    if path.is_file():
        return True
    try:
        info = yaml.safe_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        listed = sorted(Path(rel).name for rel in info["relative_file_paths"])
        said = {t["topic_metadata"]["name"]: int(t["message_count"])
                for t in info["topics_with_message_count"]}
    except Exception:  # missing, cut short, not a rosbag2 metadata file
        return False
    if listed != sorted(f.name for f in files):
        return False
    from mcap.reader import make_reader

    counts: dict[str, int] = {}
    try:
        for f in files:
            with f.open("rb") as fh:
                summary = make_reader(fh).get_summary()
            if summary is None or summary.statistics is None:
                return False
            for cid, n in summary.statistics.channel_message_counts.items():
                topic = summary.channels[cid].topic
                counts[topic] = counts.get(topic, 0) + n
    except Exception:
        return False
    return all(said.get(t, 0) == n for t, n in counts.items())
