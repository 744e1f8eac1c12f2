"""Vectorised CDR encoding/decoding of fixed-layout ROS 2 messages (pure numpy; no mcap import).

ROS 2 serialises messages as CDR: a 4-byte encapsulation header (``00 01 00 00`` = little-endian
CDR), then the fields in order, each primitive aligned to its own size counted from the end of the
header; a string is a uint32 length (including the NUL), its UTF-8 bytes and a NUL; a sequence is a
uint32 count followed by its elements.

When every string and sequence length is fixed (joint names, frame ids and array lengths do not
change within a file), every message has the same size and each number sits at a fixed offset. A
:class:`FixedLayout` describes such a message as a numpy structured dtype, so T messages are
encoded or decoded in one array operation, bit-exactly. Byte equality with the reference encoder
(``mcap_ros2``) is checked in tests/test_cdr.py.
"""

from __future__ import annotations

import numpy as np

CDR_LE_HEADER = b"\x00\x01\x00\x00"


class FixedLayout:
    """Builder + codec for one fixed-size CDR message type.

    Call the builder methods in field order; constants (strings, sequence counts) are baked in,
    variables get a name. ``encode(**columns)`` takes one (T,) or (T, n) array per variable and
    returns T messages; ``decode(messages)`` returns the columns, or None if the messages do not
    have exactly this layout (size or any constant byte differs).
    """

    def __init__(self) -> None:
        self._fields: list[tuple[str, object, int]] = []  # (name, numpy format, absolute offset)
        self._consts: dict[str, bytes] = {}
        self._pos = 0  # offset counted from the end of the encapsulation header
        self._const_bytes("_header", CDR_LE_HEADER, from_header=False)

    # ----------------------------------------------------------------------------- builder
    def _align(self, size: int) -> None:
        self._pos += (-self._pos) % size

    def _const_bytes(self, name: str, data: bytes, from_header: bool = True) -> None:
        offset = 4 + self._pos if from_header else 0
        self._fields.append((name, f"V{len(data)}", offset))
        self._consts[name] = data
        if from_header:
            self._pos += len(data)

    def const_uint32(self, value: int) -> FixedLayout:
        """A constant uint32 (e.g. a sequence count)."""
        self._align(4)
        self._const_bytes(f"_c{len(self._fields)}", int(value).to_bytes(4, "little"))
        return self

    def const_string(self, text: str) -> FixedLayout:
        """A constant string: uint32 length incl. NUL, UTF-8 bytes, NUL."""
        data = text.encode("utf-8")
        self.const_uint32(len(data) + 1)
        self._const_bytes(f"_s{len(self._fields)}", data + b"\0")
        return self

    def const_string_seq(self, texts: list[str]) -> FixedLayout:
        """A constant ``string[]``."""
        self.const_uint32(len(texts))
        for text in texts:
            self.const_string(text)
        return self

    def var(self, name: str, code: str, count: int | None = None) -> FixedLayout:
        """A variable primitive (numpy code '<i4', '<u4', '<f8', ...): a scalar, or ``count``
        consecutive values (a column of shape (T, count))."""
        size = np.dtype(code).itemsize
        self._align(size)
        self._fields.append((name, code if count is None else (code, (count,)), 4 + self._pos))
        self._pos += size * (1 if count is None else count)
        return self

    def float64_seq(self, name: str | None, count: int) -> FixedLayout:
        """A ``float64[]`` of fixed length ``count`` (count 0 writes just the length; name unused)."""
        self.const_uint32(count)
        if count:
            self.var(name, "<f8", count)
        return self

    # ------------------------------------------------------------------------------- codec
    @property
    def dtype(self) -> np.dtype:
        """Packed structured dtype of one message (padding bytes are unnamed, hence zero)."""
        names, formats, offsets = zip(*self._fields)
        return np.dtype(
            {"names": list(names), "formats": list(formats), "offsets": list(offsets), "itemsize": 4 + self._pos}
        )

    @property
    def variables(self) -> tuple[str, ...]:
        """Names of the variable fields, in order."""
        return tuple(n for n, _, _ in self._fields if n not in self._consts)

    def encode(self, **columns: np.ndarray) -> list[bytes]:
        """T messages from one array per variable (leading axis T); one message if there are none."""
        if set(columns) != set(self.variables):
            raise ValueError(f"encode needs exactly the variables {list(self.variables)}, got {sorted(columns)}")
        n = {len(np.asarray(c)) for c in columns.values()} or {1}
        if len(n) != 1:
            raise ValueError(f"all columns need the same leading length, got {sorted(n)}")
        arr = np.zeros(n.pop(), dtype=self.dtype)
        for name, data in self._consts.items():
            arr[name] = np.void(data)
        for name, values in columns.items():
            arr[name] = values
        size = arr.dtype.itemsize
        raw = arr.tobytes()
        return [raw[i : i + size] for i in range(0, len(raw), size)]

    def decode(self, messages: list[bytes]) -> dict[str, np.ndarray] | None:
        """Columns (leading axis T) of T messages, or None if any message is not of this layout."""
        size = self.dtype.itemsize
        if any(len(m) != size for m in messages):
            return None
        arr = np.frombuffer(b"".join(messages), dtype=self.dtype)
        for name, data in self._consts.items():
            if not np.all(arr[name] == np.void(data)):
                return None
        return {name: np.array(arr[name]) for name in self.variables}
