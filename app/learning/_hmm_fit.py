"""Baum-Welch for one symbol with hmmlearn (imported only where HMMs are fitted)."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from hmmlearn.base import ConvergenceMonitor  # type: ignore[import-untyped]
from hmmlearn.hmm import GaussianHMM  # type: ignore[import-untyped]

from app.learning._hmm_start import _EMPTY_STATE_MASS, _initial_parameters, _SymbolFit

log = logging.getLogger("app.learning.hmm_bank")


class _QuietMonitor(ConvergenceMonitor):  # type: ignore[misc]
    """hmmlearn's convergence monitor, reporting at debug level instead of stderr/warning."""

    def report(self, log_prob: float) -> None:
        if self.history and log_prob - self.history[-1] < -np.sqrt(np.finfo(float).eps):
            log.debug(
                "EM log-likelihood decreased from %r to %r at iteration %d",
                self.history[-1],
                log_prob,
                self.iter + 1,
            )
        log.debug("EM iteration %d: log-likelihood %r", self.iter + 1, log_prob)
        self.history.append(log_prob)
        self.iter += 1


class _GuardedGaussianHMM(GaussianHMM):  # type: ignore[misc]
    """GaussianHMM with our initialisation and a guarded diagonal M-step.

    The M-step floors every variance at ``min_covar`` (hmmlearn's diagonal M-step does not):
    the expected complete log-likelihood is unimodal in each variance, so the clipped value is
    the constrained maximiser and EM stays monotone. States without posterior mass and
    transition rows without counts keep their previous values instead of becoming NaN or zero.
    """

    def _init(self, X: np.ndarray, lengths: np.ndarray | None = None) -> None:
        # startprob_, transmat_, means_ and covars_ are set by the caller.
        self._check_and_set_n_features(X)

    def _do_mstep(self, stats: dict[str, np.ndarray]) -> None:
        old_means, old_covars = self.means_.copy(), self._covars_.copy()
        old_transmat = self.transmat_.copy()
        # 0/0 for states or rows without posterior mass; those are restored below.
        with np.errstate(divide="ignore", invalid="ignore"):
            super()._do_mstep(stats)
        empty = stats["post"] < _EMPTY_STATE_MASS
        self.means_[empty] = old_means[empty]
        self._covars_[empty] = old_covars[empty]
        no_counts = ~(self.transmat_.sum(axis=1) > 0)
        self.transmat_[no_counts] = old_transmat[no_counts]
        np.maximum(self._covars_, self.min_covar, out=self._covars_)


def fit_symbol(
    symbol: int,
    X: np.ndarray,
    lengths: np.ndarray,
    *,
    n_states: int,
    topology: str,
    n_iter: int,
    tol: float,
    min_covar: float,
    seed: int,
    start: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[int, _SymbolFit]:
    """Baum-Welch for one symbol on its sequences (runs in a joblib or Dask worker), from
    ``start`` (startprob, transmat, means, covars) when given, else from `_initial_parameters`."""
    began = time.perf_counter()
    n = min(n_states, max(2, int(lengths.min())))
    if start is not None:
        startprob, transmat, means, covars = (np.array(a, dtype=np.float64) for a in start)
    else:
        startprob, transmat, means, covars = _initial_parameters(
            X, lengths, n, topology, min_covar, seed
        )
    model = _GuardedGaussianHMM(
        n_components=n,
        covariance_type="diag",
        min_covar=min_covar,
        covars_prior=0.0,  # plain maximum likelihood; min_covar guards the variances
        n_iter=n_iter,
        tol=tol,
        params="stmc",
        init_params="",
        random_state=seed,
        implementation="log",  # "scaling" exponentiates raw densities, which underflow here
    )
    model.monitor_ = _QuietMonitor(tol, n_iter, False)
    model.startprob_, model.transmat_ = startprob, transmat
    model.means_, model.covars_ = means, covars
    model.fit(X, lengths)
    fit = _SymbolFit(
        startprob=np.asarray(model.startprob_, dtype=np.float64),
        transmat=np.asarray(model.transmat_, dtype=np.float64),
        means=np.asarray(model.means_, dtype=np.float64),
        covars=np.array(model._covars_, dtype=np.float64),
        history=np.array(model.monitor_.history, dtype=np.float64),
        seconds=time.perf_counter() - began,
    )
    log.debug(
        "symbol %d: %d states, %d EM iterations, %.2f s", symbol, n, fit.history.size, fit.seconds
    )
    return symbol, fit


_Call = tuple[Callable[..., Any], tuple[Any, ...], dict[str, Any]]


def fit_batch(calls: Sequence[_Call]) -> list[Any]:
    """Run several ``joblib.delayed`` calls (function, args, kwargs) in order: one Dask task."""
    return [function(*args, **kwargs) for function, args, kwargs in calls]
