"""Row-wise vector operations over (n, 3) arrays, for the NumPy side of the law."""
from __future__ import annotations

import numpy as np


def cross(a, b):
    """Row-wise cross product of (n, 3) arrays; several times faster than np.cross here."""
    a0, a1, a2 = a[:, 0], a[:, 1], a[:, 2]
    b0, b1, b2 = b[:, 0], b[:, 1], b[:, 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[:, 0] = a1 * b2 - a2 * b1
    out[:, 1] = a2 * b0 - a0 * b2
    out[:, 2] = a0 * b1 - a1 * b0
    return out
