"""MCAP storage for the bags the package writes: zstd-compressed chunks with chunk, data and
summary CRCs, through rosbags' own writer.

Why: rosbags' MCAP writer stores chunks uncompressed and every CRC as 0, so a recording of grids
is large (65 k cells per message) and a flipped byte passes every reader and ``mcap doctor``.
``ros2 bag record`` (the mcap C++ writer) writes CRCs by default; bags made here should be as
trustworthy. The writer below is rosbags' with three changes: chunks are zstd-compressed
(rosbags' ``CompressionMode.STORAGE``), each chunk records the CRC-32 of its uncompressed
records, and after the footer is written the DataEnd and Footer CRCs are filled in from the file.
Everything else (schemas, channels, indexes, the rosbag2 metadata record and ``metadata.yaml``)
is rosbags', so the bags stay exactly what rosbags, rosbag2 and the ``mcap`` library read.

zstd at its default level is deterministic, so a bag made twice from the same messages is the
same bytes (the bundled simulator bags rely on it).
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from io import BytesIO
from pathlib import Path
from typing import Literal

from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.storage_mcap import (
    McapWriter,
    PendingChunk,
    write_record,
    write_string,
    write_uint16,
    write_uint32,
    write_uint64,
)

__all__ = ["CheckedWriter", "check_summary_crc", "fill_crcs", "verify_mcap"]

_MAGIC = b"\x89MCAP\x30\r\n"
# opcode, record length, summary_start, summary_offset_start, crc
_FOOTER = struct.Struct("<BQQQI")
_DATA_END_SIZE = 1 + 8 + 4  # opcode, length, data_section_crc
_OP_FOOTER, _OP_DATA_END = 0x02, 0x0F


class _CheckedMcapWriter(McapWriter):
    """rosbags' MCAP storage writer, with the CRC of each chunk's uncompressed records."""

    def close_chunk(self) -> None:
        # rosbags' close_chunk, except for the uncompressed CRC (rosbags writes 0)
        raw = self.chunk.bio.getvalue()
        rec = BytesIO()
        write_uint64(rec, self.chunk.message_start_time)
        write_uint64(rec, self.chunk.message_end_time)
        write_uint64(rec, len(raw))
        write_uint32(rec, zlib.crc32(raw))
        compressed = self.compressor(raw)
        write_string(rec, self.compression)
        write_uint64(rec, len(compressed))
        rec.write(compressed)

        chunk_start = self.bio.tell()
        write_record(self.bio, 0x06, rec)
        chunk_end = self.bio.tell()

        offsets: list[tuple[int, int]] = []
        for cid, msgs in self.chunk.msgs.items():
            offsets.append((cid, self.bio.tell()))
            rec = BytesIO()
            write_uint16(rec, cid)
            write_uint32(rec, len(msgs) * 16)
            for ts, offset in msgs:
                write_uint64(rec, ts)
                write_uint64(rec, offset)
            write_record(self.bio, 0x07, rec)

        rec = BytesIO()
        write_uint64(rec, self.chunk.message_start_time)
        write_uint64(rec, self.chunk.message_end_time)
        write_uint64(rec, chunk_start)
        write_uint64(rec, chunk_end - chunk_start)
        write_uint32(rec, len(offsets) * 10)
        for cid, offset in offsets:
            write_uint16(rec, cid)
            write_uint64(rec, offset)
        write_uint64(rec, self.bio.tell() - chunk_end)
        write_string(rec, self.compression)
        write_uint64(rec, len(compressed))
        write_uint64(rec, len(raw))
        self.chunks.append(rec)

        self.chunk = PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))

    def close(self, version: int, metadata: str) -> None:
        super().close(version, metadata)
        fill_crcs(self.path)


def fill_crcs(path: Path) -> None:
    """Write the data-section CRC (DataEnd) and the summary CRC (Footer) of a finished MCAP file.

    rosbags leaves both 0 ("not computed"). The summary starts right after the DataEnd record
    (rosbags writes nothing in between), which locates both records from the footer alone.
    """
    with open(path, "r+b") as f:
        data = f.read()
        end = len(data) - len(_MAGIC) - _FOOTER.size
        op, length, summary_start, _, _ = _FOOTER.unpack_from(data, end)
        data_end = summary_start - _DATA_END_SIZE
        if (
            op != _OP_FOOTER
            or length != 20
            or data_end < len(_MAGIC)
            or data[data_end] != _OP_DATA_END
        ):
            raise ValueError(
                f"{path}: not the MCAP layout rosbags writes (footer/DataEnd not found)"
            )
        data_crc = zlib.crc32(data[:data_end])
        summary_crc = zlib.crc32(data[summary_start : end + _FOOTER.size - 4])
        f.seek(data_end + 9)
        f.write(struct.pack("<I", data_crc))
        f.seek(end + _FOOTER.size - 4)
        f.write(struct.pack("<I", summary_crc))


class CheckedWriter(Writer):
    """rosbags' rosbag2 ``Writer`` whose MCAP files carry zstd chunks and CRCs (module doc)."""

    STORAGE_PLUGINS = {**Writer.STORAGE_PLUGINS, StoragePlugin.MCAP: _CheckedMcapWriter}

    def __init__(self, path: Path | str, *, version: Literal[8, 9] = 9) -> None:
        super().__init__(path, version=version, storage_plugin=StoragePlugin.MCAP)
        self.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)


def check_summary_crc(path: Path | str) -> None:
    """Raise ``ValueError`` when an MCAP file's summary (its index) does not match its CRC.

    Cheap (reads the footer and the summary only), so the bag reader runs it on open: rosbags
    checks chunk CRCs as it decompresses, but trusts the index it seeks by. Files without a
    summary CRC (0, e.g. rosbags-written bags) pass.
    """
    path = Path(path)
    with open(path, "rb") as f:
        size = f.seek(0, 2)
        if size < 2 * len(_MAGIC) + _FOOTER.size:
            raise ValueError(f"{path}: {size} bytes is too short to be an MCAP file")
        f.seek(size - len(_MAGIC) - _FOOTER.size)
        tail = f.read()
        op, _, summary_start, _, summary_crc = _FOOTER.unpack_from(tail)
        if op != _OP_FOOTER or tail[-len(_MAGIC) :] != _MAGIC:
            raise ValueError(f"{path}: no MCAP footer at the end of the file (truncated?)")
        if not summary_crc or not summary_start:
            return
        if summary_start > size:
            raise ValueError(f"{path}: the footer points past the end of the file")
        f.seek(summary_start)
        summary = f.read(size - len(_MAGIC) - 4 - summary_start)
    if zlib.crc32(summary) != summary_crc:
        raise ValueError(
            f"{path}: summary CRC mismatch (the index at the end of the file is damaged)"
        )


def verify_mcap(path: Path | str) -> None:
    """Check every CRC of an MCAP file (chunks, data section, summary) with the ``mcap`` library.

    Raises ``ValueError`` naming the first mismatch; a CRC of 0 means "not computed" and passes,
    as the MCAP specification says.
    """
    from mcap.exceptions import McapError
    from mcap.stream_reader import StreamReader

    path = Path(path)
    data = path.read_bytes()
    end = len(data) - len(_MAGIC) - _FOOTER.size
    try:
        op, _, summary_start, _, summary_crc = _FOOTER.unpack_from(data, end)
    except struct.error as err:
        raise ValueError(f"{path}: too short to be an MCAP file") from err
    if data[: len(_MAGIC)] != _MAGIC or data[-len(_MAGIC) :] != _MAGIC or op != _OP_FOOTER:
        raise ValueError(f"{path}: not an MCAP file (magic or footer missing)")
    if (
        summary_crc
        and summary_start
        and zlib.crc32(data[summary_start : end + _FOOTER.size - 4]) != summary_crc
    ):
        raise ValueError(
            f"{path}: summary CRC mismatch (the index at the end of the file is damaged)"
        )
    try:
        for _ in StreamReader(
            BytesIO(data), skip_magic=False, emit_chunks=False, validate_crcs=True
        ).records:
            pass
    except (McapError, ValueError, struct.error, EOFError, IndexError) as err:
        raise ValueError(f"{path}: {err}") from err
    except Exception as err:  # noqa: BLE001 - zstd/lz4 raise their own error types on garbage
        raise ValueError(f"{path}: damaged chunk ({type(err).__name__}: {err})") from err
