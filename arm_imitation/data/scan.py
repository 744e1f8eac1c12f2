"""Front-to-back scan of an MCAP file with every integrity check the format offers.

Uses ``mcap.stream_reader.StreamReader`` (chunk CRCs, data-section CRC) plus the footer's summary
CRC, which the stream reader does not check. A scan stops at the first damage and keeps every record
before it: a chunk's messages are only released once the whole chunk has been read and its CRC
passed, so a cut or corrupt file yields exactly its complete chunks.
"""

from __future__ import annotations

import io
import zlib
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Attachment, Channel, Footer, Header, Message, Metadata, Schema, Statistics
from mcap.stream_reader import StreamReader


@dataclass
class Scan:
    """Records of one file; ``complete`` is True only if the footer was reached and all CRCs passed."""

    header: Header | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: dict[int, list[Message]] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    attachments: dict[str, Attachment] = field(default_factory=dict)
    statistics: Statistics | None = None
    footer: Footer | None = None
    complete: bool = False
    error: str | None = None


def _summary_crc_ok(data: bytes, footer: Footer) -> bool:
    """The footer's CRC32 covers the summary section and the footer up to the CRC (MCAP spec)."""
    if footer.summary_crc == 0:
        return True
    start = footer.summary_start or len(data) - 8 - 29  # no summary: just the footer's fields
    return zlib.crc32(data[start : len(data) - 8 - 4]) == footer.summary_crc


def scan_file(path: Path) -> Scan:
    """Every record of the file, read front to back with CRC checks, up to the first damage."""
    scan = Scan()
    data = path.read_bytes()
    records = StreamReader(io.BytesIO(data), validate_crcs=True, record_size_limit=len(data)).records
    try:
        for rec in records:
            if isinstance(rec, Message):
                scan.messages.setdefault(rec.channel_id, []).append(rec)
            elif isinstance(rec, (Schema, Channel)):
                (scan.schemas if isinstance(rec, Schema) else scan.channels).setdefault(rec.id, rec)
            elif isinstance(rec, Metadata):
                scan.metadata[rec.name] = dict(rec.metadata)
            elif isinstance(rec, Attachment):
                scan.attachments[rec.name] = rec
            elif isinstance(rec, Header):
                scan.header = rec
            elif isinstance(rec, Statistics):
                scan.statistics = rec
            elif isinstance(rec, Footer):
                scan.footer = rec
    except Exception as exc:  # noqa: BLE001 - any parse failure means a damaged file
        scan.error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        return scan
    if scan.footer is not None and not _summary_crc_ok(data, scan.footer):
        scan.error = "summary section CRC mismatch"
        return scan
    scan.complete = scan.footer is not None
    return scan


def topic_channels(scan: Scan) -> dict[str, Channel]:
    """Channel per topic (the first one if a topic has several; read_demo rejects that)."""
    channels: dict[str, Channel] = {}
    for ch in scan.channels.values():
        channels.setdefault(ch.topic, ch)
    return channels


def duplicate_topics(scan: Scan) -> list[str]:
    topics = [ch.topic for ch in scan.channels.values()]
    return sorted({t for t in topics if topics.count(t) > 1})
