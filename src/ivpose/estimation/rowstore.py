"""Rows appended at the end and forgotten from the front, in amortised O(1).

The streaming estimator receives sensor rows a few at a time and forgets the
old ones (bounded memory over any flight). Concatenating arrays at every
arrival copies the whole buffer each time; :class:`RowStore` keeps
preallocated arrays instead, hands out views of the live rows (contiguous,
so the compiled kernels take them as before), and moves the live rows to a
new allocation only when the end is reached, with room for as many again.
Memory stays within twice the most rows kept at once (and 64 rows).
"""

from __future__ import annotations

import numpy as np

#: Smallest allocation (rows).
MIN_CAPACITY = 64


class RowStore:
    """Parallel float arrays of rows (same count), appended at the end, dropped at the front.

    Parameters
    ----------
    shapes : tuple of tuple of int
        Shape of one row of each array (``()``: a scalar per row).
    """

    def __init__(self, *shapes: tuple[int, ...]) -> None:
        self._shapes = shapes
        self._data = [np.empty((MIN_CAPACITY, *s)) for s in shapes]
        self._start = self._stop = 0

    def __len__(self) -> int:
        return self._stop - self._start

    def view(self, i: int) -> np.ndarray:
        """The live rows of array ``i`` (a view; valid until the next :meth:`append`)."""
        return self._data[i][self._start : self._stop]

    def append(self, *blocks: np.ndarray) -> None:
        """Append ``m`` rows to every array (``blocks[i]`` of shape ``(m, *shapes[i])``)."""
        m = blocks[0].shape[0]
        if self._stop + m > self._data[0].shape[0]:
            live = len(self)
            cap = max(MIN_CAPACITY, 2 * (live + m))
            data = []
            for arr, s in zip(self._data, self._shapes, strict=True):
                new = np.empty((cap, *s))
                new[:live] = arr[self._start : self._stop]
                data.append(new)
            self._data, self._start, self._stop = data, 0, live
        for arr, block in zip(self._data, blocks, strict=True):
            arr[self._stop : self._stop + m] = block
        self._stop += m

    def drop_front(self, k: int) -> None:
        """Forget the ``k`` oldest rows."""
        self._start += min(max(int(k), 0), len(self))
