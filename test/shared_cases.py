"""States, inputs and a finite-difference Jacobian shared by the model and filter tests."""
from __future__ import annotations

from collections.abc import Callable
import math

import numpy as np

STATES = [np.array([2.0, -1.0, 0.5, 0.7]), np.array([-3.0, 0.4, -1.2, -2.9]),
          np.array([0.3, 2.2, 0.0, math.pi - 1e-3])]
INPUTS = [np.array([0.5, 0.1, 0.0, -0.5, 0.5, -0.2, 0.1, 0.5]),
          np.array([-0.3, 0.0, 0.2, 1.1, 0.8, 0.3, -0.1, -0.8])]


def numeric_jacobian(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray,
                     eps: float = 1e-6) -> np.ndarray:
    """Central differences of f at x, column by column."""
    cols = []
    for k in range(x.size):
        dx = np.zeros_like(x)
        dx[k] = eps
        cols.append((f(x + dx) - f(x - dx)) / (2 * eps))
    return np.stack(cols, axis=1)
