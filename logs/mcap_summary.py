"""The end of an MCAP file: DataEnd, the summary section, its offsets, the Footer and the magic.

Written once by :meth:`flatuav.logs.mcap_writer.LogWriter.close` after the last chunk. The summary
repeats every Schema and Channel, then one Statistics record, the ChunkIndex and MetadataIndex
records, and a SummaryOffset per group; the Footer's CRC covers the summary and the Footer's own
leading fields (MCAP spec, "Footer"). Times are ns; no frame applies.
"""

from __future__ import annotations

import zlib

from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.writer import MCAP0_MAGIC

from .mcap_chunks import ChunkStats, RecordStream


def write_summary(out: RecordStream, schemas: list[Schema], channels: list[Channel],
                  stats: ChunkStats, chunk_indexes: list[ChunkIndex],
                  metadata_indexes: list[MetadataIndex], metadata_count: int) -> None:
    """Write DataEnd, the summary section, the footer and the closing magic, then flush.

    Parameters
    ----------
    out:
        The file's stream (its offset locates the summary).
    schemas, channels:
        Every Schema and Channel record written in the data section, in id order.
    stats:
        Message statistics of all chunks (:class:`flatuav.logs.mcap_chunks.ChunkStats`).
    chunk_indexes, metadata_indexes:
        One index record per chunk / metadata record written.
    metadata_count:
        Number of metadata records written.
    """
    builder = RecordBuilder()
    DataEnd(data_section_crc=0).write(builder)
    out.write(builder.end())
    summary_start = out.offset
    summary = RecordBuilder()
    offsets: list[SummaryOffset] = []

    def group(opcode: Opcode, records: list) -> None:
        if not records:
            return
        begin = summary.count
        for record in records:
            record.write(summary)
        offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + begin,
                                     group_length=summary.count - begin))

    group(Opcode.SCHEMA, schemas)
    group(Opcode.CHANNEL, channels)
    group(Opcode.STATISTICS, [Statistics(
        message_count=stats.message_count, schema_count=len(schemas),
        channel_count=len(channels), attachment_count=0,
        metadata_count=metadata_count, chunk_count=len(chunk_indexes),
        message_start_time=stats.start or 0, message_end_time=stats.end,
        channel_message_counts=dict(stats.per_channel))])
    group(Opcode.CHUNK_INDEX, chunk_indexes)
    group(Opcode.METADATA_INDEX, metadata_indexes)
    summary_offset_start = summary_start + summary.count
    for offset in offsets:
        offset.write(summary)
    summary_data = summary.end()
    out.write(summary_data)
    footer_prefix = bytes([int(Opcode.FOOTER)]) + (20).to_bytes(8, "little")
    footer_prefix += summary_start.to_bytes(8, "little")
    footer_prefix += summary_offset_start.to_bytes(8, "little")
    crc = zlib.crc32(footer_prefix, zlib.crc32(summary_data))
    builder = RecordBuilder()
    Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
           summary_crc=crc).write(builder)
    out.write(builder.end())
    out.write(MCAP0_MAGIC)
    out.stream.flush()
