"""Metrics that compare trajectories."""

import numpy as np
from dtaidistance import dtw_ndim


def dtw_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Dynamic time warping distance between the trajectories a (n, D) and b (m, D).

    The square root of the sum, over the pairs of points matched by the optimal warping path, of their squared
    Euclidean distance (the convention of `dtaidistance`). It is not divided by the length of the path, so it grows
    with the number of points: compare trajectories sampled alike.
    """
    # The C implementation is about 1000x faster than the pure Python default; it needs writable float64 copies.
    a, b = np.array(a, dtype=np.float64, order="C"), np.array(b, dtype=np.float64, order="C")
    return float(dtw_ndim.distance(a, b, use_c=True))
