"""Fast columnar batches for ``RecordingStream.send_columns``: Arrow arrays built straight from numpy.

Rerun's generic ``Archetype.columns()`` / ``TimeColumn`` conversions cost 30-450 µs per call in
Python (measured on this machine); building the Arrow arrays directly costs a few µs. The Arrow
types are taken from Rerun's own component batch classes at import time, so the data is exactly
what ``rr.Scalars.columns`` etc. would produce (tests compare the two).
"""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import rerun as rr
from rerun import ComponentColumn

_VEC3 = rr.components.Translation3DBatch([[0.0, 0.0, 0.0]]).as_arrow_array().type  # fixed_size_list<f32>[3]
_QUAT = rr.components.RotationQuatBatch([[0.0, 0.0, 0.0, 1.0]]).as_arrow_array().type  # [4]
_STRIP = rr.components.LineStrip3DBatch([[[0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]]).as_arrow_array().type
_SCALAR = rr.components.ScalarBatch([1.0]).as_arrow_array().type  # float64


class _ArrowBatch:
    """Minimal ComponentBatchLike around a prebuilt Arrow array."""

    def __init__(self, array: pa.Array) -> None:
        self._array = array

    def as_arrow_array(self) -> pa.Array:
        return self._array


class _Index:
    """TimeColumnLike around a prebuilt Arrow array (built once, shared by every rollout)."""

    def __init__(self, name: str, array: pa.Array) -> None:
        self._name, self._array = name, array

    def timeline_name(self) -> str:
        return self._name

    def as_arrow_array(self) -> pa.Array:
        return self._array


def seconds_to_ns(t: np.ndarray) -> np.ndarray:
    """(K,) seconds -> (K,) int64 nanoseconds, rounded (Rerun's own float path truncates)."""
    return np.round(np.asarray(t, dtype=np.float64) * 1e9).astype(np.int64)


def time_indexes(steps: np.ndarray, times: np.ndarray) -> list[_Index]:
    """``step`` (sequence) and ``sim_time`` (duration) index columns for (K,) steps and seconds."""
    ns = pa.array(seconds_to_ns(times).astype("timedelta64[ns]"), pa.duration("ns"))
    return [_Index("step", pa.array(np.asarray(steps, dtype=np.int64), pa.int64())), _Index("sim_time", ns)]


def _fixed(values: np.ndarray, dtype: pa.DataType) -> pa.Array:
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1))
    return pa.FixedSizeListArray.from_arrays(flat, type=dtype)


def scalars_column(values: np.ndarray) -> ComponentColumn:
    """(K,) or (K, n) float values -> one ``Scalars:scalars`` row of n scalars per time point."""
    values = np.asarray(values, dtype=np.float64)
    values = values[:, None] if values.ndim == 1 else values
    k, n = values.shape
    return ComponentColumn(
        rr.Scalars.descriptor_scalars(),
        _ArrowBatch(pa.array(values.reshape(-1), _SCALAR)),
        offsets=np.arange(0, k * n + 1, n, dtype=np.int32),
    )


def transform_columns(translation: np.ndarray, quat_xyzw: np.ndarray) -> list[ComponentColumn]:
    """(K, 3) m and (K, 4) (x, y, z, w) -> ``Transform3D`` translation + quaternion, one per row."""
    k = len(translation)
    offsets = np.arange(k + 1, dtype=np.int32)
    return [
        ComponentColumn(
            rr.Transform3D.descriptor_translation(), _ArrowBatch(_fixed(translation, _VEC3)), offsets=offsets
        ),
        ComponentColumn(rr.Transform3D.descriptor_quaternion(), _ArrowBatch(_fixed(quat_xyzw, _QUAT)), offsets=offsets),
    ]


def strips_column(strips: np.ndarray) -> ComponentColumn:
    """(K, P, 3) points -> one ``LineStrips3D:strips`` row per time point holding one P-point strip."""
    k, p, _ = strips.shape
    points = _fixed(strips.reshape(-1, 3), _VEC3)
    one_strip = pa.ListArray.from_arrays(pa.array(np.arange(0, k * p + 1, p, dtype=np.int32)), points, type=_STRIP)
    return ComponentColumn(
        rr.LineStrips3D.descriptor_strips(), _ArrowBatch(one_strip), offsets=np.arange(k + 1, dtype=np.int32)
    )


def colors_column(descriptor, rgb, k: int) -> ComponentColumn:
    """The same colour (3,) uint8 RGB on each of k rows, for component ``descriptor`` (e.g. strip colours)."""
    packed = rr.components.ColorBatch([rgb]).as_arrow_array()
    return ComponentColumn(
        descriptor,
        _ArrowBatch(pa.array(np.repeat(packed.to_numpy(), k), packed.type)),
        offsets=np.arange(k + 1, dtype=np.int32),
    )
