"""Metrics that compare trajectories."""

import numpy as np
from dtaidistance import dtw_ndim


def dtw_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Dynamic time warping distance between the trajectories a (n, D) and b (m, D).

    The square root of the sum, over the pairs of points matched by the optimal warping path, of their squared
    Euclidean distance (the convention of `dtaidistance`). It is not divided by the length of the path, so it grows
    with the number of points: compare trajectories sampled alike.
    """
    # The C implementation is about 1000x faster than dtaidistance's pure Python default.
    return float(
        dtw_ndim.distance(
            np.ascontiguousarray(a, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64), use_c=True
        )
    )
