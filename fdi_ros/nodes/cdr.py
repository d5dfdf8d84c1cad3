"""``diagnostic_msgs/DiagnosticArray`` as little-endian CDR bytes, written and read in Python.

At the rotor's rates (2 kHz measurements, 500 estimates/s) rclpy's per-message path is a
large share of the nodes' CPU: building the ``KeyValue`` objects of one estimate (37 of them)
took ~0.1 ms, converting them to C and serialising in ``publish`` another ~0.1–0.4 ms, and
``deserialize_message`` in the detector ~0.13 ms (measured, docs/ROTOR.md "Speed"). Both
nodes can instead publish the serialised bytes (``Publisher.publish(bytes)`` reaches typed
subscribers unchanged) and subscribe raw. :func:`encode_array` writes exactly the
``DiagnosticArray`` the typed path would (same strings; checked against rclpy's
deserialiser in ``test/test_rotor_cdr.py``), :func:`parse_array` reads one (``None`` if the
bytes do not parse: the caller falls back to rclpy). ROS-free.

CDR layout (XCDR1, the encapsulation header ``00 01 00 00``; alignment relative to the
payload): ``header.stamp`` (int32 sec, uint32 nanosec), ``header.frame_id`` (string),
``status`` (uint32 count, then per status: octet level, strings name, message, hardware_id,
``values``: uint32 count of (string key, string value)). A CDR string is a uint32 length
including the terminating NUL, the bytes, the NUL.
"""
from __future__ import annotations

import struct

_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_HEAD = b"\x00\x01\x00\x00"          # CDR_LE encapsulation, options 0
_PAD = (b"", b"\x00\x00\x00", b"\x00\x00", b"\x00")   # by offset % 4
_pack = _U32.pack

#: CDR bytes of a string (length, bytes, NUL), without the alignment before it; memoised
#: for the keys and names (a bounded cache: values are not memoised)
_STR_CACHE: dict = {}


def cdr_string(s: str) -> bytes:
    b = _STR_CACHE.get(s)
    if b is None:
        e = s.encode()
        b = _pack(len(e) + 1) + e + b"\x00"
        if len(_STR_CACHE) < 4096:
            _STR_CACHE[s] = b
    return b


def encode_array(sec: int, nanosec: int, statuses, frame_id: str = "") -> bytes:
    """CDR bytes of a ``DiagnosticArray`` stamped ``sec``/``nanosec`` with ``statuses`` =
    ``[(level int 0–255, name, message, hardware_id, [(key, value str), ...]), ...]``."""
    parts = [_HEAD, _STAMP.pack(sec, nanosec)]
    s = cdr_string(frame_id)
    parts.append(s)
    o = 8 + len(s)                     # offset in the payload (after the 4-byte header)
    parts.append(_PAD[o % 4])
    o += (-o) % 4
    parts.append(_pack(len(statuses)))
    o += 4
    ap = parts.append
    for level, name, message, hw, values in statuses:
        ap(bytes((level,)))
        o += 1
        for txt in (name, message, hw):
            ap(_PAD[o % 4])
            o += (-o) % 4
            b = cdr_string(txt)
            ap(b)
            o += len(b)
        ap(_PAD[o % 4])
        o += (-o) % 4
        ap(_pack(len(values)))
        o += 4
        for k, v in values:
            ap(_PAD[o % 4])
            o += (-o) % 4
            b = cdr_string(k)
            ap(b)
            o += len(b)
            ap(_PAD[o % 4])
            o += (-o) % 4
            e = v.encode()
            ap(_pack(len(e) + 1))
            ap(e)
            ap(b"\x00")
            o += len(e) + 5
    return b"".join(parts)


def parse_array(buf):
    """``(sec, nanosec, [(level int, name, message, hardware_id, {key: value}), ...])`` of
    the CDR bytes of a ``DiagnosticArray``, or ``None`` if they do not parse (big-endian or
    malformed: the caller falls back to rclpy's deserialiser)."""
    b = bytes(buf)
    n_b = len(b)
    try:
        if n_b < 16 or b[1] != 1:               # CDR_LE / PL_CDR_LE only
            return None
        unpack = _U32.unpack_from
        sec, nsec = _STAMP.unpack_from(b, 4)
        o = 12

        def string(o):
            o += (-(o - 4)) % 4
            n, = unpack(b, o)
            o += 4
            if n == 0 or o + n > n_b:
                raise ValueError("bad string")
            return b[o:o + n - 1].decode(), o + n

        _, o = string(o)                        # frame_id
        o += (-(o - 4)) % 4
        count, = unpack(b, o)
        o += 4
        out = []
        for _ in range(count):
            level = b[o]
            o += 1
            name, o = string(o)
            message, o = string(o)
            hw, o = string(o)
            o += (-(o - 4)) % 4
            nv, = unpack(b, o)
            o += 4
            vals = {}
            for _ in range(nv):
                k, o = string(o)
                v, o = string(o)
                vals[k] = v
            out.append((level, name, message, hw, vals))
        if o > n_b:
            return None
    except (struct.error, UnicodeDecodeError, ValueError, IndexError):
        return None
    return sec, nsec, out
