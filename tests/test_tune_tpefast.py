"""TPE's log_ndtr and erf compiled (emoswarm.tune.tpefast): the same doubles as Optuna's own,
bit for bit, on the branches' edges and a million draws; the same errors; and a TPE search asks
the same trials with them as without them."""

from __future__ import annotations

import math

import numpy as np
import optuna
import pytest
from optuna.distributions import FloatDistribution
from optuna.samplers._tpe import _erf, _truncnorm

from emoswarm.tune import tpefast

optuna.logging.set_verbosity(optuna.logging.WARNING)


def optunas(a: np.ndarray) -> np.ndarray:
    """Optuna's own ``_log_ndtr``, whatever is installed in its module."""
    with np.errstate(invalid="ignore"):
        return np.frompyfunc(_truncnorm._log_ndtr_single, 1, 1)(a).astype(float)


def test_the_same_doubles_as_optunas_log_ndtr():
    rng = np.random.default_rng(7)
    x = np.concatenate(
        [tpefast.probes()]
        + [rng.normal(0, s, 250_000) for s in (1.0, 5.0, 30.0)]
        + [rng.uniform(-90, 40, 250_000)]
    )
    assert tpefast.same_doubles(tpefast.log_ndtr(x), optunas(x))
    # a**2 is pow(a, 2.0) in Python, not always a * a: the draws below -20 include such values
    assert any(v**2 != v * v for v in x[x <= -20].tolist())


def test_the_same_doubles_as_optunas_erf():
    rng = np.random.default_rng(8)
    for scale in (0.3, 1.0, 3.0, 10.0):
        x = rng.normal(0, scale, (1999,))  # Optuna's loop of math.erf (below 2000 values)
        assert tpefast.same_doubles(tpefast.erf(x), _erf.erf(x))
    x = np.concatenate([tpefast.probes(), rng.normal(0, 2, 200_000)])
    for chunk in np.array_split(x, 200):
        assert tpefast.same_doubles(tpefast.erf(chunk), _erf.erf(chunk))
    big = rng.normal(0, 2, (50, 60))  # from 2000 values on: Optuna's own NumPy erf
    assert tpefast.same_doubles(tpefast.erf(big), _erf.erf(big))
    small = rng.normal(0, 2, (3, 24))
    assert tpefast.erf(small).shape == (3, 24) and tpefast.erf(np.empty((0, 3))).shape == (0, 3)
    assert tpefast.same_doubles(tpefast.erf(small), _erf.erf(small))


def test_shapes_and_an_overflowing_square():
    x = np.array([[1.0, -30.0], [7.0, -math.inf]])
    got = tpefast.log_ndtr(x)
    assert got.shape == x.shape and tpefast.same_doubles(got, optunas(x))
    assert tpefast.log_ndtr(np.empty(0)).shape == (0,)
    for f in (tpefast.log_ndtr, optunas):  # Python's a**2 overflows: both raise
        with pytest.raises(OverflowError):
            f(np.array([1.0, -1e300]))


def test_install_puts_it_in_optunas_module():
    assert tpefast.install()
    assert _truncnorm._log_ndtr is tpefast.log_ndtr and _truncnorm.erf is tpefast.erf
    assert tpefast.install()  # once per process


def _search(n: int = 40) -> list[dict]:
    dists = {
        "x": FloatDistribution(1.0, 100.0),
        "y": FloatDistribution(1.0, 100.0),
        "lr": FloatDistribution(0.25, 4.0, log=True),
    }
    study = optuna.create_study(
        direction="maximize",
        sampler=optuna.samplers.TPESampler(seed=11, constant_liar=True),
    )
    inflight = []
    for _ in range(n):
        inflight.append(study.ask(dists))
        if len(inflight) == 2:
            t = inflight.pop(0)
            study.tell(t, -((t.params["x"] - 30) ** 2) - t.params["y"] + math.log(t.params["lr"]))
    return [t.params for t in study.trials]


def test_tpe_asks_the_same_trials(monkeypatch):
    assert tpefast.install()
    fast = _search()
    monkeypatch.setattr(_truncnorm, "_log_ndtr", tpefast._optuna_log_ndtr)
    monkeypatch.setattr(_truncnorm, "erf", tpefast._optuna_erf)
    assert _search() == fast
