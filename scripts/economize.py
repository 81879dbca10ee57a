#!/usr/bin/env python3
"""Coefficients for the kernels' `ln` and `atan` polynomials, by Chebyshev economization.

Usage: scripts/economize.py ln|atan KEEP [SOURCE_TERMS]

Both series are r(w) = sum_k c_k w^k in w = s^2 (ln: c_k = 1/(2k+3), ln m = 2s(1 + s^2 r)) or
w = u^2 (atan: c_k = (-1)^k/(2k+3), atan u = u(1 - w r)), and both use r only through w*r, so
an error e in r is an error below W*e relative to the result (W the largest w):

  ln    s = (m - 1)/(m + 1), m in [sqrt(1/2), sqrt(2)):  W = (3 - 2 sqrt 2)^2 = 0.029437...
  atan  u after the reduction to |u| <= tan(pi/16):      W = tan^2(pi/16)    = 0.039566...

The Taylor series to SOURCE_TERMS terms (default 16; its tail is below 1e-21 on [0, W]) is
written in Chebyshev polynomials on [0, W], and the highest are dropped down to KEEP terms. The
sum of the dropped Chebyshev coefficients bounds the error of the truncated polynomial
everywhere on [0, W]; that bound is printed, then the coefficients rounded to f64, highest
power first (as `horner_n` takes them). Exact rational arithmetic throughout.

benches/PERFORMANCE.md, sixteenth round. Not a CI step: run it to check or regenerate the
tables in src/filter/vmath.rs and src/model.rs.
"""
import sys
from fractions import Fraction
from math import comb, factorial


def chebyshev_t(n):
    """T_n's coefficients in the power basis, lowest first (exact integers)."""
    t = [[1], [0, 1]]
    for k in range(2, n + 1):
        a = [0] + [2 * c for c in t[k - 1]]
        b = t[k - 2] + [0] * (len(a) - len(t[k - 2]))
        t.append([x - y for x, y in zip(a, b)])
    return t[n]


def economize(c, w_max, keep):
    """(coefficients in w, lowest first, keep of them; the error bound on [0, w_max])."""
    n = len(c) - 1
    # w = w_max (x + 1) / 2 maps x in [-1, 1] onto [0, w_max].
    px = [Fraction(0)] * (n + 1)
    for k, ck in enumerate(c):
        scale = ck * (w_max / 2) ** k
        for j in range(k + 1):
            px[j] += scale * comb(k, j)
    bound = Fraction(0)
    for m in range(n, keep - 1, -1):
        tm = chebyshev_t(m)
        lead = px[m] / 2 ** (m - 1)  # x^m's coefficient in T_m is 2^(m-1)
        for j, t in enumerate(tm):
            px[j] -= lead * t
        assert px[m] == 0
        bound += abs(lead)  # |T_m| <= 1 on [-1, 1]
    # Back to w: x = 2w/w_max - 1.
    out = [Fraction(0)] * keep
    for j, pj in enumerate(px[:keep]):
        for i in range(j + 1):
            out[i] += pj * comb(j, i) * (Fraction(2) / w_max) ** i * (-1) ** (j - i)
    return out, bound


def main():
    if len(sys.argv) not in (3, 4) or sys.argv[1] not in ("ln", "atan", "sin", "cos"):
        sys.exit(__doc__.split("\n\n")[1])
    kind, keep = sys.argv[1], int(sys.argv[2])
    terms = int(sys.argv[3]) if len(sys.argv) == 4 else 16
    if kind == "ln":
        # sqrt 2 rounded down, so W rounded up: the bound covers the whole range.
        w_max = 17 - 12 * Fraction(14142135623730950, 10**16)
        c = [Fraction(1, 2 * k + 3) for k in range(terms)]
    elif kind == "atan":
        # tan(pi/16) = 0.19891236737965800691..., rounded up.
        w_max = Fraction(198912367379659, 10**15) ** 2
        c = [Fraction((-1) ** k, 2 * k + 3) for k in range(terms)]
    else:
        # |a| <= 0.8: the model's range for its series (the kernels reduce to pi/4 < 0.8).
        w_max = Fraction(16, 25)
        if kind == "sin":
            c = [Fraction((-1) ** (k + 1), factorial(2 * k + 3)) for k in range(terms)]
        else:
            c = [Fraction((-1) ** k, factorial(2 * k + 2)) for k in range(terms)]
    out, bound = economize(c, w_max, keep)
    tail = abs(c[-1]) * w_max ** (terms - 1)
    print(f"{kind}: W = {float(w_max):.7f}, {keep} terms from {terms}: error in r below "
          f"{float(bound):.3e} (the source's tail {float(tail):.1e}), relative to the result "
          f"below {float(bound * w_max):.2e} = {float(bound * w_max) / 2**-53:.3f} ulp")
    for v in reversed(out):
        print(f"    {float(v)!r},")


if __name__ == "__main__":
    main()
