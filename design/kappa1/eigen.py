"""Kernel-independent eigenvectors for kappa1's extreme directions (issue 14 item 5)."""
from __future__ import annotations

import numpy as np


def canonical_eigenvectors(S, tol=1e-9):
    """Eigenvectors (columns, ascending eigenvalues) of the symmetric S that do not depend on the
    LAPACK kernel (issue 14 item 5): inside an eigenspace of a repeated eigenvalue (within tol of
    the largest |eigenvalue|) eigh's basis is arbitrary, so the basis is the Gram-Schmidt of the
    eigenspace's projector applied to e_1, e_2, ...; every vector's first entry above 1e-6 is positive."""
    w, V = np.linalg.eigh(0.5 * (S + S.T))
    out, i, n = [], 0, len(w)
    while i < n:
        j = i + 1
        while j < n and w[j] - w[i] <= tol * max(1.0, float(np.abs(w).max())):
            j += 1
        B, basis = V[:, i:j], []
        for k in range(n if j - i > 1 else 0):
            v = (B @ B.T)[:, k]
            for b in basis:
                v = v - (b @ v) * b
            if np.linalg.norm(v) > 1e-6:
                basis.append(v / np.linalg.norm(v))
            if len(basis) == j - i:
                break
        for v in (basis if j - i > 1 else [B[:, 0]]):
            out.append(v if v[np.flatnonzero(np.abs(v) > 1e-6)[0]] > 0 else -v)
        i = j
    return w, np.column_stack(out)
