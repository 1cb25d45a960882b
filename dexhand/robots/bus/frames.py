"""Status-packet framing for the driver: find, verify and decode servo replies in a byte buffer.

The checked bus reads the line into its own buffer and cuts replies out of it here instead of
using the SDKs' ``rxPacket`` (a busy loop that reads one packet at a time): it must know exactly
which bytes a corrupted reply took, so that one bad reply does not swallow the next good one.
After a checksum/CRC failure only the header is skipped and the search starts again, so a reply
cut in half does not hide the reply behind it. A frame that passes its check must also be
followed by nothing or by the start of a header: a reply cut short and completed by the bytes
of the next one passes Feetech's 8-bit checksum once in 256 (measured in the fault matrix), and
then the bytes after it are the middle of that next reply. Where that next reply was cut too,
nothing follows: a Feetech frame is refused also when it holds the head of a reply of its own
length (header, ID, the same length byte), which is what such a merge looks like (a cut reply
of motor 15 completed by motor 16's cut one passed as 15's temperature, 181 for 32, at 20 %
cut replies); real data would have to hold FF FF, an ID and that length byte in a row.

Feetech: ``FF FF id len err params.. checksum`` (checksum = ~sum of id..params).
Dynamixel 2.0: ``FF FF FD 00 id len_lo len_hi 55 err params.. crc_lo crc_hi`` with ``FF FF FD``
stuffed as ``FF FF FD FD`` inside.
"""

from __future__ import annotations

from collections.abc import Callable

# What a parser returns for a frame that failed its checksum/CRC or was malformed (its header
# has been skipped); None means "no complete frame in the buffer yet".
CORRUPT = "corrupt"
Frame = tuple[int, int, bytes]  # (servo id, error byte, data bytes)
Parser = Callable[[bytearray], "Frame | str | None"]

FEETECH_HEADER = b"\xff\xff"
DXL_HEADER = b"\xff\xff\xfd\x00"
DXL_STATUS = 0x55
FEETECH_OVERHEAD = 6  # header 2, id, length, error, checksum
FEETECH_MAX_LENGTH = 250  # the SDK rejects a longer length byte (RXPACKET_MAX_LEN)
DXL_OVERHEAD = 11  # header 4, id, length 2, instruction, error, crc 2


def _drop_junk(buf: bytearray, header: bytes) -> bool:
    """Discard bytes before the first header; False if no complete header is in ``buf``."""
    start = buf.find(header)
    if start < 0:
        keep = next(  # the longest tail that may be the start of a header
            (n for n in range(min(len(header) - 1, len(buf)), 0, -1) if buf.endswith(header[:n])),
            0,
        )
        del buf[: len(buf) - keep]
        return False
    del buf[:start]
    return True


def _merged(buf: bytearray, total: int, header: bytes) -> bool:
    """Whether the bytes after a frame of ``total`` bytes do not begin a header."""
    after = bytes(buf[total : total + len(header)])
    return not header.startswith(after)


def take_feetech_status(buf: bytearray) -> Frame | str | None:
    """Pop one Feetech status frame from ``buf`` (see the module docstring)."""
    while True:
        if not _drop_junk(buf, FEETECH_HEADER):
            return None
        if len(buf) < 4:
            return None
        sid, length = buf[2], buf[3]
        if sid == 0xFF:  # FF FF FF ...: the header starts one byte later
            del buf[:1]
            continue
        if sid > 0xFD or not 2 <= length <= FEETECH_MAX_LENGTH:
            del buf[:2]
            return CORRUPT
        total = 4 + length
        if len(buf) < total:
            return None
        if (~sum(buf[2 : total - 1])) & 0xFF != buf[total - 1] or _merged(
            buf, total, FEETECH_HEADER
        ):
            del buf[:2]
            return CORRUPT
        inner = buf.find(FEETECH_HEADER, 2, total)
        if 0 <= inner < total - 3 and buf[inner + 3] == length:  # a reply's head of this size
            del buf[:2]
            return CORRUPT
        frame = (sid, buf[4], bytes(buf[5 : total - 1]))
        del buf[:total]
        return frame


def take_dynamixel_status(buf: bytearray) -> Frame | str | None:
    """Pop one Dynamixel 2.0 status frame from ``buf`` (see the module docstring)."""
    if not _drop_junk(buf, DXL_HEADER):
        return None
    if len(buf) < 7:
        return None
    length = buf[5] | buf[6] << 8
    if length < 4 or length > 1024:
        del buf[:4]
        return CORRUPT
    total = 7 + length
    if len(buf) < total:
        return None
    pkt = bytes(buf[:total])
    if crc16(pkt[:-2]) != pkt[-2] | pkt[-1] << 8 or _merged(buf, total, DXL_HEADER):
        del buf[:4]
        return CORRUPT
    del buf[:total]
    body = pkt[7:-2].replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd")
    if body[0] != DXL_STATUS:  # an instruction packet (an echo, another master): not a reply
        return CORRUPT
    return pkt[4], body[1], body[2:]


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = (((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)) & 0xFFFF
        table.append(crc)
    return table


_CRC_TABLE = _crc_table()


def crc16(data: bytes) -> int:
    """Dynamixel protocol 2.0 CRC-16 (polynomial 0x8005, no reflection, init 0)."""
    crc = 0
    for byte in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
    return crc
