"""Decoders of the snake-rl wire messages: postcard `TransitionBatch` and `Policy`.

Follows keyexprs/README.md (the wire format) exactly; no third-party postcard library.
Every decoder raises `Malformed` or `WrongSchema`, never anything else, on bad bytes.
"""

import struct

import numpy as np

SCHEMA_VERSION = 4  # keyexprs/src/codec.rs: SCHEMA_VERSION
TRANSITION_BYTES = 25  # keyexprs/src/batch.rs: TRANSITION_BYTES
SOURCES = ("sim", "real")  # keyexprs/src/keys.rs: Source, in variant order

# flags bits of a packed record (batch.rs)
HAS_DISPLACEMENT = 1
WALL_CONTACT = 2
OFF_CELL = 4

# One packed record, little-endian, no padding: 4+2+2+4+1+4+4+4 = 25 bytes.
RECORD_DTYPE = np.dtype(
    [
        ("state", "<u4"),
        ("action", "<u2"),
        ("outcome", "<u2"),
        ("reward", "<f4"),
        ("flags", "u1"),
        ("forward", "<f4"),
        ("lateral", "<f4"),
        ("turn", "<f4"),
    ]
)
assert RECORD_DTYPE.itemsize == TRANSITION_BYTES


class Malformed(ValueError):
    """The bytes are not a message of this schema."""


class WrongSchema(ValueError):
    """A well-formed start, but another schema version."""

    def __init__(self, got):
        super().__init__(f"schema version {got}, expected {SCHEMA_VERSION}")
        self.got = got


class Reader:
    """Reads postcard values from a byte string, front to back."""

    def __init__(self, data):
        self.data = bytes(data)
        self.pos = 0

    def take(self, n):
        """The next `n` raw bytes."""
        if n > len(self.data) - self.pos:
            raise Malformed(f"needs {n} bytes at offset {self.pos}, has {len(self.data) - self.pos}")
        out = self.data[self.pos : self.pos + n]
        self.pos += n
        return out

    def varint(self, bits):
        """An unsigned LEB128 varint of a `bits`-wide integer, as postcard reads it: at most
        ceil(bits/7) bytes, and the last of that many holds only the remaining bits."""
        max_bytes = (bits + 6) // 7
        out = 0
        for i in range(max_bytes):
            b = self.take(1)[0]
            out |= (b & 0x7F) << (7 * i)
            if b & 0x80 == 0:
                if i == max_bytes - 1 and b > (1 << (bits % 7)) - 1:
                    raise Malformed(f"varint overflows u{bits} at offset {self.pos - 1}")
                return out & ((1 << bits) - 1)
        raise Malformed(f"varint longer than {max_bytes} bytes at offset {self.pos}")

    def u16(self):
        return self.varint(16)

    def u32(self):
        return self.varint(32)

    def u64(self):
        return self.varint(64)

    def ivarint(self, bits):
        """A signed integer: zigzag over a varint (no field of schema 4 is signed)."""
        n = self.varint(bits)
        return (n >> 1) ^ -(n & 1)

    def f32(self):
        return struct.unpack("<f", self.take(4))[0]

    def f64(self):
        return struct.unpack("<d", self.take(8))[0]

    def byte_string(self):
        """A varint length (u64) and that many bytes."""
        return self.take(self.u64())

    def string(self):
        """A varint length and that many bytes of UTF-8."""
        raw = self.byte_string()
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as e:
            raise Malformed(f"string is not UTF-8: {e}") from None

    def seq(self, item):
        """A varint count and that many `item()`s."""
        n = self.u64()
        if n > len(self.data) - self.pos:  # every item takes at least one byte
            raise Malformed(f"sequence of {n} items in {len(self.data) - self.pos} bytes")
        return [item() for _ in range(n)]

    def variant(self, names):
        """A unit enum variant: its index as a u32 varint."""
        i = self.u32()
        if i >= len(names):
            raise Malformed(f"enum variant {i}, expected one of 0..{len(names) - 1}")
        return names[i]

    def finish(self):
        """Refuses trailing bytes."""
        if self.pos != len(self.data):
            raise Malformed(f"{len(self.data) - self.pos} trailing bytes")


def _schema(r):
    try:
        version = r.u16()
    except Malformed as e:
        raise Malformed(f"no schema version: {e}") from None
    if version != SCHEMA_VERSION:
        raise WrongSchema(version)


def decode_batch(payload):
    """A `TransitionBatch`: a dict of its header fields and `records`, a numpy array of
    `RECORD_DTYPE` (a copy, one row per transition)."""
    r = Reader(payload)
    _schema(r)
    batch = {
        "schema_version": SCHEMA_VERSION,
        "fleet": r.string(),
        "env_hash": r.u64(),
        "source": r.variant(SOURCES),
        "worker_id": r.string(),
        "run_id": r.u64(),
        "seq": r.u64(),
        "low_water": r.u64(),
        "policy_version": r.u64(),
    }
    packed = r.byte_string()
    r.finish()
    if len(packed) % TRANSITION_BYTES:
        raise Malformed(f"packed transitions of {len(packed)} bytes: not a multiple of {TRANSITION_BYTES}")
    batch["records"] = np.frombuffer(packed, dtype=RECORD_DTYPE).copy()
    return batch


def decode_policy(payload):
    """A postcard `Policy`: a dict with the JSON view's field names (keyexprs/src/policy.rs)."""
    r = Reader(payload)
    _schema(r)
    p = {
        "schema_version": SCHEMA_VERSION,
        "fleet": r.string(),
        "env_hash": r.u64(),
        "version": r.u64(),
        "agent": r.string(),
        "actions": r.seq(r.u16),
        "values": r.seq(r.f64),
        "knownness": r.seq(r.f32),
        "types": r.seq(r.u32),
        "n_types": r.u32(),
        "sim_transitions": r.u64(),
        "real_transitions": r.u64(),
        "issued_at_unix_ms": r.u64(),
    }
    r.finish()
    return p


def check_records(records):
    """Why the records break the flag rules of batch.rs (unknown bits; a wall or off-cell
    bit, or nonzero floats, without a displacement), or None when they keep them."""
    flags = records["flags"]
    if np.any(flags & ~np.uint8(HAS_DISPLACEMENT | WALL_CONTACT | OFF_CELL)):
        return "unknown flag bits"
    raw = records.view(np.uint8).reshape(-1, TRANSITION_BYTES)
    without = (flags & HAS_DISPLACEMENT) == 0
    # Without a displacement, bytes 12..25 (flags and floats) are all zero.
    if np.any(without & raw[:, 12:].any(axis=1)):
        return "wall/off-cell bit or displacement without the displacement flag"
    return None
