"""H-polytopes {x : A x <= b} as plain data (the input set U in the controllers and the plant)."""
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class HPolytope:
    A: np.ndarray
    b: np.ndarray

    @classmethod
    def of(cls, A, b):
        return cls(np.asarray(A, float), np.asarray(b, float))

    def excess(self, x):
        """max_i (a_i x - b_i): <= 0 inside."""
        return float(np.max(self.A @ np.asarray(x, float) - self.b))
