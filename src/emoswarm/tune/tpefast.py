"""Two of Optuna's TPE functions compiled by Numba, bit for bit the same as Optuna's own.

TPE samples its candidates through the inverse CDF of truncated Gaussians and scores them with
their densities (``optuna.samplers._tpe._truncnorm``). Two of its functions are Python loops
over the elements of small arrays: ``_log_ndtr`` (``np.frompyfunc`` over ``_log_ndtr_single``,
evaluated at every step of a Newton iteration, some 300 calls per ask) and ``erf`` below 2000
values (``math.erf`` of each, in a list). They were about a fifth of an ask's CPU time (0.3 to
0.4 ms of 2.7 on a loaded two-core machine). :func:`log_ndtr` and :func:`erf` are the same
statements compiled: the same IEEE double operations in the same order (no fast-math, so
neither reassociation nor fused multiply-adds), the same C library functions (``math.erf``,
``math.erfc`` and ``math.log`` call the C library's ``erf``, ``erfc`` and ``log``, as Numba
does; Python's ``a**2`` is its ``pow(a, 2.0)``, which is not always ``a * a``, so the exponent
reaches the compiled code at run time, where LLVM cannot make it a multiplication), and the
constants computed by Python as Optuna's module computes them. So every value is the same
double, and TPE asks the same trials: tests/test_tune_tpefast.py compares them with Optuna's
on the branches' edges and a million draws, and a seeded search's trials with and without.

:func:`install` (called by :func:`emoswarm.tune.run.make_sampler` for TPE) puts them in
Optuna's module after checking them against Optuna's own on :func:`probes`; with an Optuna
whose functions differ, or on any mismatch, it leaves Optuna as it is.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from numba import njit

__all__ = ["erf", "install", "log_ndtr"]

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
_optuna_erf = None


@njit(cache=True)
def _erf_flat(x: np.ndarray) -> np.ndarray:
    out = np.empty(x.size)
    for i in range(x.size):
        out[i] = math.erf(x[i])
    return out


def erf(x: np.ndarray) -> np.ndarray:
    """``optuna.samplers._tpe._erf.erf``, which below 2000 values is ``math.erf`` of each in a
    Python loop: that loop compiled (the C library's ``erf``, as ``math.erf``); from 2000
    values on, Optuna's own (its NumPy port of FreeBSD's erf)."""
    if x.size >= 2000:
        return (_optuna_erf or _reference_erf)(x)
    x = np.asarray(x, dtype=float)
    return _erf_flat(x.ravel()).reshape(x.shape)


def _reference_erf(x: np.ndarray) -> np.ndarray:
    from optuna.samplers._tpe._erf import erf

    return erf(x)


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
    """Put :func:`log_ndtr` and :func:`erf` in place of Optuna's ``_log_ndtr`` and ``erf`` in
    ``optuna.samplers._tpe._truncnorm`` (once per process), after checking that each gives the
    same doubles as Optuna's on :func:`probes`; True when they are in place."""
    global _optuna_log_ndtr, _optuna_erf
    import warnings

    try:
        from optuna.samplers._tpe import _truncnorm
    except ImportError:
        return False
    if _optuna_log_ndtr is not None:
        return _truncnorm._log_ndtr is log_ndtr and _truncnorm.erf is erf
    theirs = getattr(_truncnorm, "_log_ndtr", None), getattr(_truncnorm, "erf", None)
    if None in theirs:
        return False
    x = probes()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # NaN's invalid-value warning
        if not same_doubles(theirs[0](x), log_ndtr(x)):
            return False
        if not all(same_doubles(theirs[1](v), erf(v)) for v in (x, x[:7].reshape(1, 7))):
            return False
    _optuna_log_ndtr, _optuna_erf = theirs
    _truncnorm._log_ndtr, _truncnorm.erf = log_ndtr, erf
    return True
