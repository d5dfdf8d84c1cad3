"""``diagnostic_msgs/DiagnosticArray`` as little-endian CDR bytes, written and read in Python.

At the rotor's rates (2 kHz measurements, 500 estimates/s) rclpy's per-message path is a
large share of the nodes' CPU: building the ``KeyValue`` objects of one estimate (37 of them),
converting them to C and serialising them in ``publish``, and ``deserialize_message`` in the
detector (measured in docs/ROTOR.md, "Speed"). Both
nodes can instead publish the serialised bytes (``Publisher.publish(bytes)`` reaches typed
subscribers unchanged) and subscribe raw. :func:`encode_array` writes exactly the
``DiagnosticArray`` the typed path would (same strings; checked against rclpy's
deserialiser in ``test/test_rotor_cdr.py``), :func:`parse_array` reads one (``None`` if the
bytes do not parse: the caller falls back to rclpy). :func:`cdr_string`,
:func:`cdr_string_last`, :func:`array_head` and ``LEVEL_OCTETS`` are the pieces, for a
writer that encodes constant parts once (``fdi_ros.fleet.status``). ROS-free.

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
_pack = _U32.pack

#: NUL + padding after a string of k bytes so that the next uint32 is aligned, by k % 4
#: (the string's own length field starts aligned: 4 + k + 1 + pad ≡ 0 mod 4)
_TAIL = (b"\x00\x00\x00\x00", b"\x00\x00\x00", b"\x00\x00", b"\x00")
_KEY_CACHE: dict = {}


def cdr_string(s: str) -> bytes:
    """The CDR string of ``s`` (it starts 4-aligned) padded to a multiple of 4 so that the
    next field is aligned too; memoised (the first 4096 distinct strings)."""
    b = _KEY_CACHE.get(s)
    if b is None:
        e = s.encode()
        b = _pack(len(e) + 1) + e + _TAIL[len(e) % 4]
        if len(_KEY_CACHE) < 4096:
            _KEY_CACHE[s] = b
    return b


_key = cdr_string


def cdr_string_last(s: str) -> bytes:
    """The CDR string of ``s`` without padding (the last value of a status)."""
    e = s.encode()
    return _pack(len(e) + 1) + e + b"\x00"


def array_head(sec: int, nanosec: int, count: int, frame_id: str = "") -> bytes:
    """The bytes of a ``DiagnosticArray`` up to its first status: encapsulation, header,
    the number of statuses (the statuses follow, each from its level octet)."""
    return _HEAD + _STAMP.pack(sec, nanosec) + _key(frame_id) + _pack(count)


def encode_array(sec: int, nanosec: int, statuses, frame_id: str = "") -> bytes:
    """CDR bytes of a ``DiagnosticArray`` stamped ``sec``/``nanosec`` with ``statuses`` =
    ``[(level int 0–255, name, message, hardware_id, [(key, value str), ...]), ...]``.

    Every string followed by a 4-aligned field is written padded (:func:`_key`, ``_TAIL``),
    so each starts aligned; the last value of a status is not (the next status starts with
    its level octet, which takes the bytes right after it): ``r`` is the offset modulo 4
    there, and the level octet is followed by the padding to the name's length field."""
    parts = [_HEAD, _STAMP.pack(sec, nanosec), _key(frame_id), _pack(len(statuses))]
    ext = parts.extend
    r = 0
    for level, name, message, hw, values in statuses:
        ext((_LEVEL[r][level], _key(name), _key(message), _key(hw), _pack(len(values))))
        r = 0
        if values:
            for k, v in values[:-1]:
                e = v.encode()
                ext((_key(k), _pack(len(e) + 1), e, _TAIL[len(e) % 4]))
            k, v = values[-1]
            e = v.encode()
            ext((_key(k), _pack(len(e) + 1), e, b"\x00"))
            r = (len(e) + 1) % 4
    return b"".join(parts)


#: the level octet at offset ≡ r (mod 4) and the padding after it, by r and level
_LEVEL = tuple(tuple(bytes((i,)) + b"\x00" * ((-(r + 1)) % 4) for i in range(256)) for r in range(4))
#: public name: ``LEVEL_OCTETS[r][level]`` starts a status whose level octet is at offset ≡ r
LEVEL_OCTETS = _LEVEL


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
        # offsets o are absolute; alignment is relative to the payload (o − 4), 4 ≡ 0 mod 4
        n, = unpack(b, 12)                      # frame_id
        if n == 0:
            return None
        o = 16 + n
        o += -o % 4
        count, = unpack(b, o)
        o += 4
        out = []
        for _ in range(count):
            level = b[o]
            o += 1
            strs = []
            for _ in range(3):                  # name, message, hardware_id
                o += -o % 4
                n, = unpack(b, o)
                if n == 0:
                    return None
                strs.append(b[o + 4:o + 3 + n].decode())
                o += 4 + n
            o += -o % 4
            nv, = unpack(b, o)
            o += 4
            vals = {}
            for _ in range(nv):
                o += -o % 4
                n, = unpack(b, o)
                k0 = o + 4
                o = k0 + n
                o += -o % 4
                m, = unpack(b, o)
                if n == 0 or m == 0:
                    return None
                vals[b[k0:k0 + n - 1].decode()] = b[o + 4:o + 3 + m].decode()
                o += 4 + m
            out.append((level, strs[0], strs[1], strs[2], vals))
        if o > n_b:
            return None
    except (struct.error, UnicodeDecodeError, ValueError, IndexError):
        return None
    return sec, nsec, out
