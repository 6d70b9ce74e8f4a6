"""The iso-curves C_u (u fixed) of a Coons surface as piecewise cubic polynomials in t, evaluated by Horner's rule
on planes of coordinates. Pure numpy, no MRML."""

from __future__ import annotations

import numpy as np


def hornerCubicPoints(coefficients, s):
    """sum_p coefficients[..., p, :] s^p, p = 0..3: coefficients (..., 4, 3) and s (...); points (..., 3)."""
    s = np.asarray(s)
    shape = np.broadcast_shapes(coefficients.shape[:-2], s.shape)
    points = np.empty(shape + (3,), dtype=np.result_type(coefficients, s))
    coefficients = coefficients.reshape((1,) * (len(shape) + 2 - coefficients.ndim) + coefficients.shape)
    _horner(*(_coordinatePlanes(coefficients[..., power, :]) for power in range(4)), s, _coordinatePlanes(points))
    return points


def _coordinatePlanes(points):
    """The (3, ...) view of points (..., 3): numpy's inner loops then run along the points, not along x, y, z."""
    return points.transpose((points.ndim - 1, *range(points.ndim - 1)))


def _localShape(columns, patch, s) -> tuple:
    """The shape of the points at (columns, patch, s), broadcast together (usually that of patch and s)."""
    shape = np.shape(patch)
    if np.ndim(columns) or np.shape(s) != shape:
        shape = np.broadcast_shapes(np.shape(columns), shape, np.shape(s))
    return shape


def _horner(c0, c1, c2, c3, s, out):
    """out = ((c3 s + c2) s + c1) s + c0 on planes of coordinates (3, ...), in place on a contiguous temporary."""
    work = np.multiply(c3, s, out=np.empty(out.shape, out.dtype))
    work += c2
    work *= s
    work += c1
    work *= s
    return np.add(work, c0, out=out)


def _hornerDerivative(c1, c2, c3, s, lengthsMm, out):
    """out = ((3 c3 s + 2 c2) s + c1) / lengthsMm, on planes as _horner."""
    work = np.multiply(c3, 3.0, out=np.empty(out.shape, out.dtype))
    work *= s
    work += np.multiply(c2, 2.0, out=np.empty(out.shape, out.dtype))
    work *= s
    work += c1
    return np.divide(work, lengthsMm, out=out)


class IsoCurves:
    """The iso-curves C_u (u fixed) of a Coons surface, each a piecewise cubic polynomial in t.

    In patch k, S(u[a], t) = sum_p coefficients[a, k, p] s^p with the patch's local s = (t - knotsMm[k]) /
    lengthsMm[k] in [0, 1]: the boundary curves enter at fixed u as constants, the blending functions and the
    side splines are cubic in s. The same points as CoonsSurface.evaluate to round-off (about 1e-13 mm), at a
    fraction of its cost where many points share their u (the flattening's transversal cuts, the mesh grid).
    """

    def __init__(self, u: np.ndarray, knotsMm: np.ndarray, coefficients: np.ndarray):
        self.u = u  # (A,)
        self.knotsMm = knotsMm  # (K + 1,)
        self.lengthsMm = np.diff(knotsMm)  # (K,)
        self.coefficients = coefficients  # (A, K, 4, 3)
        self.innerKnotsMm = np.ascontiguousarray(knotsMm[1:-1])  # (K - 1,): the shared curves

    @property
    def patchCount(self) -> int:
        return len(self.lengthsMm)

    def patchAndLocal(self, t):
        """(patch, s) of parameters t, as CoonsSurface.evaluate picks the patch (the one above at a shared
        curve, the last one at the end)."""
        t = np.asarray(t, dtype=float)
        # the shared curves at or below t: np.clip(np.searchsorted(knotsMm, t, "right") - 1, 0, K - 1), NaN last
        patch = np.searchsorted(self.innerKnotsMm, t, side="right")
        return patch, (t - self.knotsMm[patch]) / self.lengthsMm[patch]

    def heightCoefficients(self, normal) -> np.ndarray:
        """(A, K, 4): the polynomials of the height n . S along each iso-curve."""
        normal = np.asarray(normal, dtype=float)
        c = self.coefficients
        return c[..., 0] * normal[0] + c[..., 1] * normal[1] + c[..., 2] * normal[2]

    def evaluate(self, columns, t) -> np.ndarray:
        """Points S(u[columns], t) (..., 3), columns and t broadcast."""
        columns, t = self._broadcast(columns, t)
        patch, s = self.patchAndLocal(t)
        return self.evaluateLocal(columns, patch, s)

    def evaluateLocal(self, columns, patch, s) -> np.ndarray:
        return self._localPoints(columns, patch, s, False)

    def derivativeT(self, columns, t) -> np.ndarray:
        """dS/dt (..., 3) at (u[columns], t), of the patch evaluate picks."""
        columns, t = self._broadcast(columns, t)
        patch, s = self.patchAndLocal(t)
        return self.derivativeLocal(columns, patch, s)

    def derivativeLocal(self, columns, patch, s) -> np.ndarray:
        """derivativeT at the patches and local s of patchAndLocal."""
        return self._localPoints(columns, patch, s, True)

    def _localPoints(self, columns, patch, s, derivative: bool) -> np.ndarray:
        points = np.empty(_localShape(columns, patch, s) + (3,))
        self.localPlanes(columns, patch, s, derivative, out=_coordinatePlanes(points))
        return points

    def localPlanes(self, columns, patch, s, derivative: bool = False, out=None) -> np.ndarray:
        """evaluateLocal (derivativeLocal) as planes of coordinates (3, ...): x, y and z each contiguous (in out,
        where given), the arithmetic of hornerCubicPoints (of derivativeT) on them."""
        s = np.asarray(s)
        shape = _localShape(columns, patch, s)
        if np.ndim(columns) == 0:  # one iso-curve: its (4, 3, K) table made contiguous, gathered by patch
            planes = np.take(np.ascontiguousarray(self.coefficients[columns].transpose(1, 2, 0)), patch, axis=2)
            planes = planes.reshape((4, 3) + (1,) * (len(shape) - np.ndim(patch)) + np.shape(patch))
        else:  # whole patches gathered (..., 4, 3), their planes strided
            gathered = np.take(self.coefficients.reshape(-1, 4, 3), np.asarray(columns) * self.patchCount + patch,
                               axis=0)
            gathered = gathered.reshape((1,) * (len(shape) + 2 - gathered.ndim) + gathered.shape)
            planes = [_coordinatePlanes(gathered[..., power, :]) for power in range(4)]
        if out is None:
            out = np.empty((3,) + shape)
        if derivative:
            return _hornerDerivative(planes[1], planes[2], planes[3], s, self.lengthsMm[patch], out)
        return _horner(planes[0], planes[1], planes[2], planes[3], s, out)

    @staticmethod
    def _broadcast(columns, t):
        columns, t = np.asarray(columns), np.asarray(t, dtype=float)
        return (columns, t) if columns.ndim == 0 else np.broadcast_arrays(columns, t)  # a scalar column broadcasts

    def grid(self, t) -> np.ndarray:
        """(len(t), A, 3): every iso-curve at every t, one matrix product per patch."""
        t = np.asarray(t, dtype=float)
        patch, s = self.patchAndLocal(t)
        columns = len(self.u)
        result = np.empty((len(t), columns, 3))
        for k in np.unique(patch):
            rows = np.flatnonzero(patch == k)
            coefficients = np.ascontiguousarray(self.coefficients[:, k].transpose(1, 0, 2)).reshape(4, columns * 3)
            # einsum on contiguous operands, not matmul: BLAS threads on such thin products are slow on a busy
            # machine, and einsum over the strided (A, 4, 3) view is slower still
            result[rows] = np.einsum("rp,pc->rc", s[rows, None] ** np.arange(4), coefficients).reshape(
                len(rows), columns, 3)
        return result
