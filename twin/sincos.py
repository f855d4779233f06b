"""Sine and cosine for the truth's kernels (twin.truth, twin.truepath), compiled
so that a loop of them runs four at a time (AVX2) instead of one libm call each.

The truth's map costs eight sines a point and a beam switch's refinement
twelve sine-cosine pairs: on this project's machines libm's sin and cos take
25-30 ns a pair, most of a fresh trial's compiled time. `sincos` is fdlibm's
algorithm (the one behind Java's StrictMath and musl): the argument reduced by
pi/2 in three parts (Cody-Waite: fdlibm's __ieee754_rem_pio2 for medium
arguments, with its second and third rounds always taken, each subtraction's
rounding error carried in the tail), then fdlibm's __kernel_sin and
__kernel_cos minimax polynomials on [-pi/4, pi/4] with the reduction's tail.
It is within one ulp of the true value, and so is glibc's: the two agree to
the last bit on about 97% of arguments and differ by one ulp on the rest. It
has no branch and no integer in it, so numba's LLVM vectorizes the array loops
`sin_into` and `sincos_into` (about 4 ns a pair here). Plain IEEE arithmetic
with no fused multiply-add: a loop and a scalar call give the same bits, on any
x86-64 and whatever the C library, which libm's sines did not promise; and
sin(-x) is -sin(x) to the bit (the nearest multiple of pi/2 rounds ties to even).

The reduction holds for |x| < MAX_ARG = 2^19 pi/2 (about 823,000 rad; the
truth's arguments at the defaults stay under about 8,100: a tooth phase of
2 pi r / 1.016 mm across a 1.3 m platen). The array loops give libm's sine and
cosine for any argument beyond it, and for infinities and NaN (NaN).

fdlibm: Copyright (C) 1993 by Sun Microsystems, Inc. All rights reserved.
Developed at SunSoft, a Sun Microsystems, Inc. business. Permission to use,
copy, modify, and distribute this software is freely granted, provided that
this notice is preserved.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: the argument range over which `sincos` is within one ulp (fdlibm's medium reduction)
MAX_ARG = 2.0 ** 19 * math.pi / 2

#: points (the map's) or switches (the refinements') whose sines a kernel takes as one loop: their
#: arguments and results (~40-100 KB) stay in the cache through the kernel's steps
BLOCK = 512

_INVPIO2 = 6.36619772367581382433e-01  # 2 / pi
_PIO2_1 = 1.57079632673412561417e+00  # the first 33 bits of pi/2
_PIO2_2 = 6.07710050630396597660e-11  # the next 33 bits
_PIO2_3 = 2.02226624871116645580e-21  # the next 33 bits
_PIO2_3T = 8.47842766036889956997e-32  # pi/2 - (_PIO2_1 + _PIO2_2 + _PIO2_3)

_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11


@njit(cache=True, inline="always")
def _kernel_sin(x, y):
    """sin(x + y) for |x| <= pi/4, y the tail of x (fdlibm __kernel_sin, iy = 1)."""
    z = x * x
    v = z * x
    r = _S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))
    return x - ((z * (0.5 * y - v * r) - y) - v * _S1)


@njit(cache=True, inline="always")
def _kernel_cos(x, y):
    """cos(x + y) for |x| <= pi/4 (fdlibm __kernel_cos's polynomial, in Horner order)."""
    z = x * x
    r = z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    hz = 0.5 * z
    w = 1.0 - hz
    return w + (((1.0 - w) - hz) + (z * r - x * y))


@njit(cache=True, inline="always")
def sincos(x):
    """(sin x, cos x), each within one ulp for |x| < MAX_ARG (beyond it, use the
    array loops below, which hand such arguments to libm); no branch, so it vectorizes."""
    fn = np.rint(x * _INVPIO2)  # the nearest multiple of pi/2, ties to even (so sin(-x) = -sin x), a float
    r = x - fn * _PIO2_1  # exact: fn has at most 20 bits and _PIO2_1 33
    # then the rest of pi/2 in two more parts, each subtraction compensated (its error kept in the
    # tail), so every argument gets fdlibm's third round, not only those that cancel the most
    t, w = r, fn * _PIO2_2
    r = t - w
    e2 = (t - r) - w
    t, w = r, fn * _PIO2_3
    r = t - w
    e3 = (t - r) - w
    w = (fn * _PIO2_3T - e2) - e3
    y0 = r - w
    y1 = (r - y0) - w
    s, c = _kernel_sin(y0, y1), _kernel_cos(y0, y1)
    q = fn - 4.0 * np.floor(fn * 0.25)  # the quadrant, fn mod 4, kept in floats
    odd = (q == 1.0) | (q == 3.0)
    a = c if odd else s
    b = s if odd else c
    sn = -a if q >= 2.0 else a
    return (x if x == 0.0 else sn), (-b if (q == 1.0) | (q == 2.0) else b)  # (sin -0 is -0)


@njit(cache=True)
def sin_into(x, out):
    """out[i] = sin x[i] over flat arrays: one vectorized loop, then libm's sine for
    the arguments outside `sincos`'s range (|x| >= MAX_ARG, inf, NaN)."""
    for i in range(x.shape[0]):
        out[i] = sincos(x[i])[0]
    for i in range(x.shape[0]):
        if not abs(x[i]) < MAX_ARG:
            out[i] = math.sin(x[i])


@njit(cache=True)
def sincos_into(x, s, c):
    """s[i], c[i] = sin x[i], cos x[i] over flat arrays: one vectorized loop, then
    libm's for the arguments outside `sincos`'s range."""
    for i in range(x.shape[0]):
        s[i], c[i] = sincos(x[i])
    for i in range(x.shape[0]):
        if not abs(x[i]) < MAX_ARG:
            s[i], c[i] = math.sin(x[i]), math.cos(x[i])
