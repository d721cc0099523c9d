"""Fixed-size binary rows: how PLY and PCD readers take x, y, z out of the bytes."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray


def xyz_from_rows(
    data: bytes, offset: int, n_rows: int, row_size: int, columns: Sequence[tuple[int, str]]
) -> NDArray[Any]:
    """x, y, z of ``n_rows`` fixed-size binary rows, read straight from the bytes.

    Parameters
    ----------
    data : bytes
        The whole file; the caller has checked that the rows fit in it.
    offset : int
        Where the first row starts, bytes.
    n_rows : int
    row_size : int
        Bytes per row.
    columns : three (offset in the row, numpy type with byte order) pairs
        Where x, y and z are in a row, e.g. ``[(0, "<f4"), (4, "<f4"), (8, "<f4")]``.

    Returns
    -------
    (N, 3) array, input frame
        A strided read-only view of ``data`` when x, y, z are adjacent values of
        one type (the usual layout: ``PointCloud`` then reads and copies them in
        one pass), else a float64 copy.
    """
    (x_at, x_type), (y_at, y_type), (z_at, z_type) = columns
    step = np.dtype(x_type).itemsize
    if x_type == y_type == z_type and y_at == x_at + step and z_at == y_at + step:
        return np.ndarray((n_rows, 3), dtype=x_type, buffer=data, offset=offset + x_at,
                          strides=(row_size, step))
    row = np.dtype({"names": ["x", "y", "z"], "formats": [x_type, y_type, z_type],
                    "offsets": [x_at, y_at, z_at], "itemsize": row_size})
    rows = np.frombuffer(data, dtype=row, count=n_rows, offset=offset)
    points = np.empty((n_rows, 3), dtype=np.float64)
    for i, axis in enumerate(("x", "y", "z")):
        points[:, i] = rows[axis]
    return points
