"""A local GP variance stand-in for the planning benchmarks until core/gpis.py is merged.

The squared-exponential kernel on augmented inputs (x, y, z, nx, ny, nz) of
method.md section 3 with the published settings (sf = 1, sn = 0.1, all w = 1),
over the k nearest training points of each query point (published k = 100; 24
here, for speed). Only the variance: planning needs no mean.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def local_gp_variance(train_points, train_normals, query_points, query_normals, k: int = 24,
                      sigma_f: float = 1.0, sigma_n: float = 0.1, chunk: int = 2048) -> np.ndarray:
    """Posterior variance at the query points from the k nearest training points."""
    x = np.hstack([train_points, train_normals])
    q = np.hstack([query_points, query_normals])
    if len(x) == 0:
        return np.full(len(q), sigma_f ** 2)
    k = min(k, len(x))
    _, idx = cKDTree(train_points).query(query_points, k, workers=2)
    idx = idx.reshape(len(q), k)
    out = np.empty(len(q))
    eye = sigma_n ** 2 * np.eye(k)
    for a in range(0, len(q), chunk):
        xi = x[idx[a:a + chunk]]
        qi = q[a:a + chunk]
        d2 = ((xi[:, :, None, :] - xi[:, None, :, :]) ** 2).sum(-1)
        kxx = sigma_f ** 2 * np.exp(-d2) + eye
        kxq = sigma_f ** 2 * np.exp(-((xi - qi[:, None, :]) ** 2).sum(-1))
        sol = np.linalg.solve(kxx, kxq[..., None])[..., 0]
        out[a:a + chunk] = np.maximum(sigma_f ** 2 - (kxq * sol).sum(1), 0.0)
    return out
