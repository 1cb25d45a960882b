"""The emulator's packet codecs: instruction packets in, status packets out, Feetech and Dynamixel.

Feetech: ``FF FF id len inst params.. checksum`` (checksum = ~sum of id..params). Dynamixel 2.0:
``FF FF FD 00 id len_lo len_hi inst params.. crc_lo crc_hi`` with byte stuffing of ``FF FF FD``.
"""

from __future__ import annotations

from collections.abc import Callable

from dexhand.robots.bus.frames import crc16


def take_packet(
    buf: bytearray, dynamixel: bool, on_bad_packet: Callable[[], None]
) -> tuple[int, int, bytes] | None:
    """Pop one valid instruction packet (id, instruction, params) from ``buf``.

    A packet that fails its checksum/CRC is discarded and reported to ``on_bad_packet``; None
    means ``buf`` holds no complete packet yet.
    """
    header = b"\xff\xff\xfd\x00" if dynamixel else b"\xff\xff"
    while True:
        start = buf.find(header)
        if start < 0:
            del buf[: max(0, len(buf) - len(header) + 1)]
            return None
        del buf[:start]
        if dynamixel:
            if len(buf) < 7:
                return None
            total = 7 + int.from_bytes(buf[5:7], "little")
            if len(buf) < total:
                return None
            pkt = bytes(buf[:total])
            del buf[:total]
            if crc16(pkt[:-2]) != int.from_bytes(pkt[-2:], "little"):
                on_bad_packet()
                continue
            body = pkt[7:-2].replace(b"\xff\xff\xfd\xfd", b"\xff\xff\xfd")
            return pkt[4], body[0], body[1:]
        if len(buf) < 4:
            return None
        total = 4 + buf[3]
        if len(buf) < total:
            return None
        pkt = bytes(buf[:total])
        if (~sum(pkt[2:-1])) & 0xFF != pkt[-1]:
            on_bad_packet()
            del buf[:2]
            continue
        del buf[:total]
        return pkt[2], pkt[4], pkt[5:-1]


def status_packet(dynamixel: bool, sid: int, error: int, params: bytes) -> bytes:
    """The status packet servo ``sid`` sends back, with its error byte and data."""
    if dynamixel:
        body = bytes([0x55, error]) + params
        body = body.replace(b"\xff\xff\xfd", b"\xff\xff\xfd\xfd")
        head = b"\xff\xff\xfd\x00" + bytes([sid]) + (len(body) + 2).to_bytes(2, "little")
        pkt = head + body
        return pkt + crc16(pkt).to_bytes(2, "little")
    pkt = bytes([sid, len(params) + 2, error]) + params
    return b"\xff\xff" + pkt + bytes([(~sum(pkt)) & 0xFF])


def _u16(data: bytes) -> int:
    return int.from_bytes(data[:2], "little")


def addr_len(dynamixel: bool, params: bytes) -> tuple[int, int, bytes]:
    """(address, length, rest) of a read or sync instruction's parameters."""
    if dynamixel:
        return _u16(params), _u16(params[2:]), params[4:]
    return params[0], params[1], params[2:]


def addr_data(dynamixel: bool, params: bytes) -> tuple[int, bytes]:
    """(address, data) of a write instruction's parameters."""
    if dynamixel:
        return _u16(params), params[2:]
    return params[0], params[1:]


def ping_params(dynamixel: bool, model_number: int) -> bytes:
    """The data of a ping reply: Dynamixel sends model number and firmware, Feetech nothing."""
    if dynamixel:
        return model_number.to_bytes(2, "little") + bytes([52])
    return b""
