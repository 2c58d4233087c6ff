"""Complex double-double arithmetic on ndarrays, for the de Hoog QD table (:mod:`hexbem.dehoog_series`)."""

from __future__ import annotations

import numpy as np

# ----------------------------------------------------------------------------
# double-double complex arithmetic for the QD table
# ----------------------------------------------------------------------------
# A complex double-double array is an ndarray X with X[0] + X[1] the real
# part and X[2] + X[3] the imaginary part (|X[1]| <= ulp(X[0])/2). Only what
# the QD algorithm and the continued-fraction recurrences need is provided.

_SPLITTER = 134217729.0  # 2**27 + 1, Veltkamp splitting for two_prod


def _two_sum(a, b):
    s = a + b
    bb = s - a
    return s, (a - (s - bb)) + (b - bb)


def _fast_two_sum(a, b):
    s = a + b
    return s, b - (s - a)


def _two_prod(a, b):
    p = a * b
    c = _SPLITTER * a
    ah = c - (c - a)
    al = a - ah
    c = _SPLITTER * b
    bh = c - (c - b)
    bl = b - bh
    return p, ((ah * bh - p) + ah * bl + al * bh) + al * bl


def _dd_add(xh, xl, yh, yl):
    # the accurate variant: QD subtracts nearly equal quotients all the time
    s1, s2 = _two_sum(xh, yh)
    t1, t2 = _two_sum(xl, yl)
    s1, s2 = _fast_two_sum(s1, s2 + t1)
    return _fast_two_sum(s1, s2 + t2)


def _dd_mul(xh, xl, yh, yl):
    p, e = _two_prod(xh, yh)
    return _fast_two_sum(p, e + (xh * yl + xl * yh))


def _dd_div(xh, xl, yh, yl):
    q1 = xh / yh
    ph, pl = _dd_mul(yh, yl, q1, 0.0)
    rh, rl = _dd_add(xh, xl, -ph, -pl)
    q2 = rh / yh
    ph, pl = _dd_mul(yh, yl, q2, 0.0)
    rh, rl = _dd_add(rh, rl, -ph, -pl)
    q3 = rh / yh
    s, e = _fast_two_sum(q1, q2)
    return _dd_add(s, e, q3, 0.0)


def _cdd(z):
    z = np.asarray(z, dtype=complex)
    out = np.zeros((4,) + z.shape)
    out[0], out[2] = z.real, z.imag
    return out


def _cdd_value(X):
    return (X[0] + X[1]) + 1j * (X[2] + X[3])


def _cdd_add(X, Y):
    return np.stack(_dd_add(X[0], X[1], Y[0], Y[1]) + _dd_add(X[2], X[3], Y[2], Y[3]))


def _cdd_sub(X, Y):
    return np.stack(_dd_add(X[0], X[1], -Y[0], -Y[1]) + _dd_add(X[2], X[3], -Y[2], -Y[3]))


def _cdd_mul(X, Y):
    a = _dd_mul(X[0], X[1], Y[0], Y[1])
    b = _dd_mul(X[2], X[3], Y[2], Y[3])
    c = _dd_mul(X[0], X[1], Y[2], Y[3])
    d = _dd_mul(X[2], X[3], Y[0], Y[1])
    return np.stack(_dd_add(a[0], a[1], -b[0], -b[1]) + _dd_add(c[0], c[1], d[0], d[1]))


def _cdd_div(X, Y):
    a = _dd_mul(Y[0], Y[1], Y[0], Y[1])
    b = _dd_mul(Y[2], Y[3], Y[2], Y[3])
    nh, nl = _dd_add(a[0], a[1], b[0], b[1])
    num = _cdd_mul(X, np.stack((Y[0], Y[1], -Y[2], -Y[3])))
    return np.stack(_dd_div(num[0], num[1], nh, nl) + _dd_div(num[2], num[3], nh, nl))


