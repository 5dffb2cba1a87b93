"""A compiled ``log_ndtr`` for Optuna's TPE sampler, bit for bit the same as Optuna's own.

TPE samples its candidates through the inverse CDF of truncated Gaussians
(``optuna.samplers._tpe._truncnorm``): a Newton iteration whose every step evaluates
``log(ndtr(x))`` element by element in Python (``np.frompyfunc`` over ``_log_ndtr_single``),
some 300 calls of a Python function per ask, about a quarter of TPE's sampling time.
:func:`log_ndtr` is that function compiled by Numba, statement for statement: the same IEEE
double operations in the same order (no fast-math, so no reassociation or fused multiply-add)
and the same C library functions (``math.erf`` and ``math.erfc`` call the C library's ``erf``
and ``erfc`` in CPython 3.11 as in Numba; ``math.log`` its ``log``), the constants computed by
Python as Optuna's module computes them. So every value is the same double, and TPE asks the
same trials (tests/test_tune_tpefast.py compares the two on edge cases and a million draws, and a
fixed sampler seed's trials).

:func:`install` puts it in Optuna's module in place of ``_log_ndtr`` after checking it against
Optuna's own function on probe values (edge cases and draws from the ranges TPE uses); with
another Optuna whose module differs, or on any mismatch, it leaves Optuna as it is.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from numba import njit

__all__ = ["install", "log_ndtr"]

# Optuna's constants, computed by Python as its module computes them
_SQRT2 = 2**0.5
_INV_SQRT2 = 1 / 2**0.5
_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
_EPS = sys.float_info.epsilon


@njit(cache=True)
def _ndtr_single(a: float) -> float:
    x = a / _SQRT2
    if x < -_INV_SQRT2:
        y = 0.5 * math.erfc(-x)
    elif x < _INV_SQRT2:
        y = 0.5 + 0.5 * math.erf(x)
    else:
        y = 1.0 - 0.5 * math.erfc(x)
    return y


@njit(cache=True)
def _log_ndtr_single(a: float, two: float) -> float:
    # ``two`` is 2.0, passed at run time: Python's ``a**2`` is the C library's pow(a, 2.0),
    # which is not always a * a (what LLVM makes of a constant exponent)
    if a > 6:
        return -_ndtr_single(-a)
    if a > -20:
        return math.log(_ndtr_single(a))

    log_LHS = -0.5 * a**two - math.log(-a) - _HALF_LOG_2PI
    last_total = 0.0
    right_hand_side = 1.0
    numerator = 1.0
    denom_factor = 1.0
    denom_cons = 1 / a**two
    sign = 1
    i = 0

    while abs(last_total - right_hand_side) > _EPS:
        i += 1
        last_total = right_hand_side
        sign = -sign
        denom_factor *= denom_cons
        numerator *= 2 * i - 1
        right_hand_side += sign * numerator * denom_factor

    return log_LHS + math.log(right_hand_side)


# Python's ``a**2`` raises OverflowError for a finite ``a`` whose square overflows, where the
# compiled one gives inf: such an ``a`` (below -1.3e154; TPE's are within some hundreds) is left
# to Optuna's own function, which raises as it would have.
_SQUARE_MAX = math.sqrt(sys.float_info.max)


@njit(cache=True)
def _log_ndtr_flat(a: np.ndarray, two: float) -> tuple[np.ndarray, bool]:
    out = np.empty(a.size)
    for i in range(a.size):
        if -_SQUARE_MAX > a[i] > -np.inf:
            return out, False
        out[i] = _log_ndtr_single(a[i], two)
    return out, True


_optuna_log_ndtr = None  # Optuna's own, once installed


def log_ndtr(a: np.ndarray) -> np.ndarray:
    """``optuna.samplers._tpe._truncnorm._log_ndtr``, compiled: ``log(ndtr(a))`` elementwise."""
    a = np.asarray(a, dtype=float)
    out, ok = _log_ndtr_flat(a.ravel(), 2.0)
    if not ok:
        return (_optuna_log_ndtr or _reference)(a)
    return out.reshape(a.shape)


def _reference(a: np.ndarray) -> np.ndarray:
    from optuna.samplers._tpe._truncnorm import _log_ndtr_single

    return np.frompyfunc(_log_ndtr_single, 1, 1)(a).astype(float)


def probes() -> np.ndarray:
    """The values :func:`install` checks on: the branches' edges, the infinities and NaN, and
    draws over the range TPE's normalised bounds and Newton steps take."""
    edges = [0.0, -0.0, 1.0, -1.0, 6.0, -20.0, 40.0, -40.0, -1e10, 1e-300, -1e-300]
    edges += [float(np.nextafter(e, d)) for e in (6.0, -20.0) for d in (-np.inf, np.inf)]
    edges += [_SQRT2 * _INV_SQRT2, -_SQRT2 * _INV_SQRT2, math.inf, -math.inf, math.nan]
    rng = np.random.default_rng(20260101)
    draws = [rng.normal(0, s, 500) for s in (1.0, 5.0, 30.0)] + [rng.uniform(-90, 40, 500)]
    return np.concatenate([np.asarray(edges), *draws])


def same_doubles(a: np.ndarray, b: np.ndarray) -> bool:
    """``a`` and ``b`` hold the same doubles, bit for bit (any NaN equal to any NaN)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape:
        return False
    nan = np.isnan(a)
    return bool(
        np.array_equal(nan, np.isnan(b)) and (a.view(np.int64) == b.view(np.int64))[~nan].all()
    )


def install() -> bool:
    """Put :func:`log_ndtr` in place of Optuna's ``_log_ndtr`` (once per process), after
    checking that both give the same doubles on :func:`probes`; True when it is in place."""
    global _optuna_log_ndtr
    import warnings

    try:
        from optuna.samplers._tpe import _truncnorm
    except ImportError:
        return False
    if _optuna_log_ndtr is not None:
        return _truncnorm._log_ndtr is log_ndtr
    theirs = getattr(_truncnorm, "_log_ndtr", None)
    if theirs is None:
        return False
    x = probes()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # NaN's invalid-value warning
        if not same_doubles(theirs(x), log_ndtr(x)):
            return False
    _optuna_log_ndtr = theirs
    _truncnorm._log_ndtr = log_ndtr
    return True
