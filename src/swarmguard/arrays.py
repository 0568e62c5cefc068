"""Named array types for signatures (as jax-md names its ``Array`` types): the name says what an
argument holds, the comment its shape and unit. They are aliases of NumPy's typed arrays, so they
cost nothing at run time; shapes are documented, not checked here (``simulate.check_inputs`` checks
them at the API's boundary).
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = ["Angles", "Bools", "Distances", "Ids", "Positions", "Speeds", "Vectors", "records"]

#: positions ``[N, 3]`` [m] (x east, y north, z up)
Positions = npt.NDArray[np.float64]
#: velocities or unit vectors ``[N, 3]`` [m/s or 1]
Vectors = npt.NDArray[np.float64]
#: angles ``[N]`` [rad] (heading ψ, path angle γ) or angular rates [rad/s]
Angles = npt.NDArray[np.float64]
#: speeds ``[N]`` [m/s]
Speeds = npt.NDArray[np.float64]
#: distances ``[N]`` or ``[N, k]`` [m]
Distances = npt.NDArray[np.float64]
#: integer ids or indices ``[N]`` or ``[N, k]`` (swarm ids, neighbour indices; -1 for none)
Ids = npt.NDArray[np.int64]
#: masks ``[N]``
Bools = npt.NDArray[np.bool_]


def records(n: int, width: int) -> np.ndarray:
    """``[n, width]`` float64 scratch whose rows start on 64-byte (cache-line) boundaries
    (``width`` a multiple of 8): per-UAV records read by UAV index from scattered places
    (``neighbors._gather``, ``rules.cells._to_cells``). NumPy aligns large arrays to 16 bytes
    only, and a record that straddles two lines costs a second miss."""
    if width % 8:
        raise ValueError(f"expected a width that is a multiple of 8, got {width}")
    buf = np.empty(n * width + 8)
    off = (-buf.ctypes.data % 64) // 8
    return buf[off : off + n * width].reshape(n, width)
