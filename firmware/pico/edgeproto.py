# edge wheel bridge: the wire protocol, device side (MicroPython, also CPython).
#
# Mirrors edge/hardware/serial_proto.py on the host; tests/test_firmware_*.py
# run this file under MicroPython (the WebAssembly port) and check the bytes
# match the host's encoder and decode with the host's parser.
#
#   payload = kind u8 | seq u32 | t_us u64 | ticks i32 | extra   (little-endian)
#   frame   = 0x00 | COBS(payload | CRC-16/CCITT-FALSE(payload) big-endian) | 0x00
#
# kinds: 1 EDGE (t_us = edge time, ticks = cumulative count after it),
#        2 HEARTBEAT (t_us = now), 3 HELLO (extra = boot id u32 | version u16).
import struct

EDGE = 1
HEARTBEAT = 2
HELLO = 3
PROTOCOL_VERSION = 1


def crc16(data, crc=0xFFFF):
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            if crc & 0x8000:
                crc = ((crc << 1) ^ 0x1021) & 0xFFFF
            else:
                crc = (crc << 1) & 0xFFFF
    return crc


def cobs_encode(data):
    out = bytearray()
    block = bytearray()
    for byte in data:
        if byte == 0:
            out.append(len(block) + 1)
            out.extend(block)
            block = bytearray()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out.extend(block)
                block = bytearray()
    out.append(len(block) + 1)
    out.extend(block)
    return out


def frame(payload):
    body = bytearray(payload)
    body.extend(struct.pack(">H", crc16(payload)))
    out = bytearray(b"\x00")
    out.extend(cobs_encode(body))
    out.append(0)
    return bytes(out)


def pack(kind, seq, t_us, ticks, boot_id=0):
    payload = struct.pack("<BIQi", kind, seq & 0xFFFFFFFF, t_us, ticks)
    if kind == HELLO:
        payload += struct.pack("<IH", boot_id & 0xFFFFFFFF, PROTOCOL_VERSION)
    return frame(payload)
