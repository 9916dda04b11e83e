"""The recorder's MCAP writer: avops's one file layout (zstd chunks, every index, the summary) by mcap's public records."""

from __future__ import annotations

import io
import itertools
import struct
import zlib
from collections import deque
from typing import Any

import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (Attachment, AttachmentIndex, Channel, Chunk, ChunkIndex, DataEnd, Footer, Header, Metadata, MetadataIndex,
                          Schema, Statistics, SummaryOffset)
from mcap.writer import LIBRARY_IDENTIFIER

__all__ = ["LIBRARY_IDENTIFIER", "McapWriter"]

_MAGIC = b"\x89MCAP0\r\n"  # the MCAP spec's magic, at both ends of a file
# a Message record per the MCAP spec: opcode, record length, channel id, sequence, log time, publish time, data
_MESSAGE_RECORD = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS_LEN = _MESSAGE_RECORD.size - 9
_OP_MESSAGE, _OP_MESSAGE_INDEX = int(Opcode.MESSAGE), int(Opcode.MESSAGE_INDEX)


class McapWriter:
    """Writes the recorder's one MCAP layout: zstd chunks, every index, schemas, channels and statistics repeated in the summary.

    mcap's `Writer.add_message` costs ~4 µs a message (six small writes and a seek per record),
    more than the recording-cost goal allows, and its Writer has no public way to add records it
    did not build. So this writer builds the Message and MessageIndex records itself, one
    `struct.pack` each, and every other record with mcap's public record classes and
    RecordBuilder. Its file is byte for byte what mcap's public Writer writes for the same calls
    (tests/test_logs_roundtrip.py compares), so Foxglove and mcap's readers read it as theirs.
    """

    def __init__(self, stream: Any, chunk_size: int) -> None:
        self._out = stream
        self._chunk_size = chunk_size
        self._records = RecordBuilder()
        # the uncompressed records of the chunk in progress: a BytesIO, not a bytearray grown by += (whose
        # resizes copied it, benchmarks/logs.py: 102-103 % of the bare writer against 116-122 %)
        self._chunk = io.BytesIO()
        self._index: dict[int, list[tuple[int, int]]] = {}  # channel id -> (log ns, offset in the chunk), in first-message order
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        # message statistics are summed per chunk rather than per message: the same totals, cheaper
        self._stats = Statistics(attachment_count=0, channel_count=0, channel_message_counts={}, chunk_count=0, message_count=0,
                                 message_end_time=0, message_start_time=0, metadata_count=0, schema_count=0)

    def _write(self, record: Any) -> int:
        """Write `record` at the end of the file; its length in bytes."""
        record.write(self._records)
        data = self._records.end()
        self._out.write(data)
        return len(data)

    def _add_to_chunk(self, record: Any) -> None:
        record.write(self._records)
        self._chunk.write(self._records.end())
        if self._chunk.tell() > self._chunk_size:
            self._close_chunk()

    def start(self, profile: str, library: str) -> None:
        """Write the magic and the header."""
        self._out.write(_MAGIC)
        self._write(Header(profile=profile, library=library))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """Add a schema (in the chunk in progress); its id, from 1."""
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._stats.schema_count += 1
        self._add_to_chunk(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        """Add a channel (in the chunk in progress); its id, from 1."""
        channel = Channel(id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding, schema_id=schema_id, metadata={})
        self._channels.append(channel)
        self._stats.channel_count += 1
        self._add_to_chunk(channel)
        return channel.id

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str, data: bytes) -> None:
        """Write an attachment between chunks."""
        offset = self._out.tell()
        self._stats.attachment_count += 1
        length = self._write(Attachment(create_time=create_time, log_time=log_time, name=name, media_type=media_type, data=data))
        self._attachment_indexes.append(AttachmentIndex(offset=offset, length=length, create_time=create_time, log_time=log_time,
                                                        data_size=len(data), name=name, media_type=media_type))

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Write a metadata record between chunks."""
        offset = self._out.tell()
        self._stats.metadata_count += 1
        length = self._write(Metadata(name=name, metadata=data))
        self._metadata_indexes.append(MetadataIndex(offset=offset, length=length, name=name))

    def add_queued(self, queue: deque[tuple[Any, ...]], counts: list[int]) -> bool:
        """Add the messages at the head of `queue` ((channel id, log ns, data, publish ns) tuples) up to
        the first other item; count them per channel id in `counts`. True when any was added."""
        if not queue or queue[0][0] is None:
            return False
        index, chunk_size, pack, popleft = self._index, self._chunk_size, _MESSAGE_RECORD.pack, queue.popleft
        write, tell = self._chunk.write, self._chunk.tell
        while queue and queue[0][0] is not None:
            channel_id, log_time, data, publish_time = popleft()
            entries = index.get(channel_id)
            if entries is None:
                entries = index[channel_id] = []
            entries.append((log_time, tell()))
            write(pack(_OP_MESSAGE, _MESSAGE_FIELDS_LEN + len(data), channel_id, 0, log_time, publish_time))
            write(data)
            counts[channel_id] += 1
            if tell() > chunk_size:
                self._close_chunk()  # a new chunk buffer; `index` emptied in place
                write, tell = self._chunk.write, self._chunk.tell
        return True

    def _close_chunk(self) -> None:
        # a chunk without messages stays open (its schemas and channels go with the next messages)
        if not self._index:
            return
        data = self._chunk.getvalue()
        compressed = zstandard.compress(data)
        index, stats = self._index, self._stats
        start = min(min(entries)[0] for entries in index.values())
        end = max(max(entries)[0] for entries in index.values())
        stats.message_start_time = start if stats.message_count == 0 else min(start, stats.message_start_time)
        stats.message_end_time = max(end, stats.message_end_time)
        per_channel = stats.channel_message_counts
        for channel_id, entries in index.items():
            per_channel[channel_id] = per_channel.get(channel_id, 0) + len(entries)
            stats.message_count += len(entries)
        stats.chunk_count += 1
        chunk_offset = self._out.tell()
        chunk_length = self._write(Chunk(compression="zstd", data=compressed, message_start_time=start, message_end_time=end,
                                         uncompressed_crc=zlib.crc32(data), uncompressed_size=len(data)))
        offsets, position, records = {}, chunk_offset + chunk_length, []
        for channel_id, entries in index.items():
            offsets[channel_id] = position
            n = len(entries)
            records.append(struct.pack(f"<BQHI{2 * n}Q", _OP_MESSAGE_INDEX, 6 + 16 * n, channel_id, 16 * n, *itertools.chain.from_iterable(entries)))
            position += 15 + 16 * n
        self._out.write(b"".join(records))
        self._chunk_indexes.append(ChunkIndex(message_start_time=start, message_end_time=end, chunk_start_offset=chunk_offset,
                                              chunk_length=chunk_length, message_index_offsets=offsets,
                                              message_index_length=position - chunk_offset - chunk_length, compression="zstd",
                                              compressed_size=len(compressed), uncompressed_size=len(data)))
        self._chunk = io.BytesIO()
        index.clear()

    def flush(self) -> None:
        """Close the chunk in progress (if it holds messages) and flush the stream."""
        self._close_chunk()
        self._out.flush()

    def finish(self) -> None:
        """Close the last chunk, write the data end, the summary, the footer and the closing magic."""
        self._close_chunk()
        self._write(DataEnd(data_section_crc=0))
        summary_start = self._out.tell()
        builder = RecordBuilder()
        groups: list[SummaryOffset] = []
        for opcode, records in ((Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels), (Opcode.STATISTICS, [self._stats]),
                                (Opcode.CHUNK_INDEX, self._chunk_indexes), (Opcode.ATTACHMENT_INDEX, self._attachment_indexes),
                                (Opcode.METADATA_INDEX, self._metadata_indexes)):
            group_start = builder.count
            for record in records:
                record.write(builder)
            groups.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + group_start, group_length=builder.count - group_start))
        offsets_start = summary_start + builder.count
        for group in groups:
            group.write(builder)
        summary = builder.end()
        # the footer's CRC covers the summary and the footer's fields before the CRC
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offsets_start), zlib.crc32(summary))
        self._out.write(summary)
        self._write(Footer(summary_start=summary_start, summary_offset_start=offsets_start, summary_crc=crc))
        self._out.write(_MAGIC)
