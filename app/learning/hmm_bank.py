"""A bank of Gaussian HMMs, one per motion symbol (Takano 2015, sec. 2.1: motion primitives).

Each symbol's HMM is fit with hmmlearn's Baum-Welch on the sequences labelled with it, by
default with a left-to-right topology (start in state 0, stay or move one state on, the last
state absorbing). Fits run in parallel over symbols with joblib, or on a Dask distributed
cluster. Scoring a clip against the whole bank is vectorised: the Gaussian log-densities of all
states of all symbols are one matrix product, and the forward pass runs over all symbols at once
(in numpy, or in a numba kernel from `app.learning._kernels`; how is `app.learning._bank_scoring`).
For banks of thousands of symbols `HMMBank.prefilter` ranks them by a cheap emission-only score
and `score(..., shortlist=n)` runs the forward pass for the best ``n`` only.
"""

from __future__ import annotations

import hashlib
import json
import logging
import threading
from collections.abc import Callable, Iterator, Mapping, MutableMapping, Sequence
from importlib.metadata import version
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.learning._bank_checks import (
    IMPLEMENTATIONS,
    _check_count,
    _check_distributions,
    _check_frames,
    _check_implementation,
    _check_lengths,
    _check_symbols,
)
from app.learning._bank_fitting import run_fits, start_arrays, symbol_seeds
from app.learning._bank_scoring import (
    SCORERS,
    BankArrays,
    Block,
    best_path,
    each_block,
    emission_weights,
    frame_features,
    split_blocks,
    symbol_ranges,
)
from app.learning._hmm_start import _has_empty_chunk, _SymbolFit

if TYPE_CHECKING:
    from hmmlearn.hmm import GaussianHMM  # type: ignore[import-untyped]

# hmmlearn (with scikit-learn), joblib, tqdm and numba load only when fitting or scoring needs
# them: describing one clip from the command line must not pay ~2 s of imports it never uses.

log = logging.getLogger(__name__)

COVARIANCE_TYPES = frozenset({"diag"})
TOPOLOGIES = frozenset({"left-to-right", "left-to-right-skip", "ergodic"})
# "auto" runs the numba kernel from this many (symbol, state) pairs on: below it numpy is about
# as fast, and importing numba and loading its cached kernels costs a second or more.
_COMPILED_FROM_STATES = 2048

# Frames `HMMBank.prefilter` looks at by default (evenly spaced over the clip).
PREFILTER_FRAMES = 16

# Held while a bank builds what its prefilter needs on first use.
_LAZY_BUILD = threading.Lock()
# Part of every fit key: bump it when `_hmm_fit.fit_symbol` or `_initial_parameters` changes
# results.
_FIT_ALGORITHM_VERSION = 1


class HMMBank:
    """One Gaussian HMM per motion symbol, with diagonal covariances.

    Parameters
    ----------
    n_states : int
        States per symbol. A symbol whose shortest training sequence has fewer frames uses
        ``min(n_states, max(2, shortest))`` states; the rest are padding (never reachable).
    covariance_type : {"diag"}
    n_iter : int
        Maximum Baum-Welch iterations per symbol.
    warm_iter : int
        Maximum iterations for a symbol given a start (`fit`'s ``warm_start``).
    tol : float
        Stop when the log-likelihood gains less than this (hmmlearn's convergence test).
    min_covar : float
        Floor on every variance, applied at initialisation and after every M-step.
    topology : {"left-to-right", "left-to-right-skip", "ergodic"}
        Left-to-right: start in state 0, stay or move one state on, the last state absorbing;
        with skips also jump two states on; ergodic: any state to any state.
    n_jobs : int
        joblib workers for fitting (ignored when ``scheduler_address`` is given).
    scheduler_address : str or None
        Address of a Dask distributed scheduler, e.g. ``"tcp://127.0.0.1:8786"``; fits then run
        on that cluster through joblib's dask backend.
    random_state : int, numpy.random.Generator or None
        Seeds one child seed per symbol, so results do not depend on scheduling.
    progress : bool
        Show a tqdm bar counting fitted symbols.

    Attributes
    ----------
    startprob_ : array, shape (n_symbols, n_states)
    transmat_ : array, shape (n_symbols, n_states, n_states)
    means_ : array, shape (n_symbols, n_states, n_features)
    covars_ : array, shape (n_symbols, n_states, n_features)
        Diagonal variances.
    n_states_ : array of int, shape (n_symbols,)
        States actually used by each symbol (the others are padding).
    n_symbols_, n_features_ : int
    fit_seconds_ : array, shape (n_symbols,)
        Wall time of each symbol's fit (NaN for banks built with `from_arrays`).
    n_iter_ : array of int, shape (n_symbols,)
        Baum-Welch iterations run.
    log_likelihoods_ : tuple of arrays, shape (n_iter_[k],)
        hmmlearn's monitor history for each symbol: total log-likelihood before each M-step.
    fit_keys_ : tuple of str, length n_symbols
        SHA-256 of everything each symbol's fit depends on (see `fit`; not set by
        `from_arrays`).
    reused_ : array of bool, shape (n_symbols,)
        Symbols whose parameters `fit` took from ``reuse`` instead of refitting.
    warm_started_ : array of bool, shape (n_symbols,)
        Symbols fitted from a ``warm_start`` (``warm_iter`` iterations).

    Notes
    -----
    The stacked scoring parameters of the whole bank are built on the first call that scores
    every symbol, and the prefilter's float32 weights on the first `prefilter` (or taken from
    `from_arrays`); a bank whose learned arrays are changed by hand must be rebuilt with
    ``from_arrays(bank.to_arrays())``. `from_arrays` keeps arrays that already have the right
    dtype without copying them, so a bank over read-only memory-mapped arrays shares them with
    every process that maps the same file. Scoring with the compiled implementation keeps a
    reusable emission buffer per thread (n_frames * n_states * n_symbols doubles, at most 64 MB).
    """

    # Emission weights of every (state, symbol) in float32 for `prefilter`: (n_states,
    # n_symbols, 2 * n_features + 1), made on its first call or given to `from_arrays`.
    _prefilter_weights: NDArray[np.float32] | None
    # prefilter's (start_bias, padding) masks, made on its first call.
    _prefilter_masks: tuple[NDArray[np.float32], NDArray[np.float32]] | None
    # The whole bank's scoring parameters in blocks, made on the first full scoring.
    _blocks: list[Block] | None
    # hmmlearn models of every symbol, for the reference scoring; made on its first call.
    _hmmlearn_models: list[GaussianHMM] | None

    def __init__(
        self,
        n_states: int = 20,
        *,
        covariance_type: str = "diag",
        n_iter: int = 20,
        warm_iter: int = 3,
        tol: float = 1e-2,
        min_covar: float = 1e-3,
        topology: str = "left-to-right",
        n_jobs: int = 1,
        scheduler_address: str | None = None,
        random_state: int | np.random.Generator | None = 0,
        progress: bool = False,
    ) -> None:
        self.n_states = n_states
        self.covariance_type = covariance_type
        self.n_iter = n_iter
        self.warm_iter = warm_iter
        self.tol = tol
        self.min_covar = min_covar
        self.topology = topology
        self.n_jobs = n_jobs
        self.scheduler_address = scheduler_address
        self.random_state = random_state
        self.progress = progress

    # ------------------------------------------------------------------ fitting

    def fit(
        self,
        X: ArrayLike,
        lengths: ArrayLike,
        symbols: ArrayLike,
        *,
        reuse: Mapping[str, Mapping[str, ArrayLike]] | None = None,
        on_symbol: Callable[[int, int], None] | None = None,
        warm_start: Sequence[Mapping[str, ArrayLike] | None] | None = None,
    ) -> HMMBank:
        """Fit one HMM per symbol.

        Parameters
        ----------
        X : array, shape (n_frames_total, n_features)
            Concatenated training sequences.
        lengths : array of int, shape (n_sequences,)
            Frames of each sequence; must sum to ``len(X)``.
        symbols : array of int, shape (n_sequences,)
            Symbol of each sequence, covering ``0 .. n_symbols - 1``; several sequences may
            share a symbol.
        reuse : mapping of str to parameters, optional
            Fitted parameters of earlier fits by fit key (an earlier bank's ``fit_keys_[k]`` ->
            its ``symbol_parameters(k)``). A symbol whose key is in it takes those parameters
            instead of being refit. The key hashes the exact inputs of the symbol's fit (its
            frames and lengths in order, the hyperparameters, the library versions, and the
            seed when the seed can change the result); Baum-Welch from our deterministic
            start is a function of those alone, so the result equals a refit. A mutable
            mapping is a fit cache: every symbol fitted here is added to it.
        on_symbol : callable(n_done, n_symbols), optional
            Called in this thread after each symbol is done (reused ones first, at once).
        warm_start : per symbol, parameters to start Baum-Welch from, or None, optional
            ``startprob``, ``transmat``, ``means`` and ``covars`` for the states the symbol uses
            (e.g. realigned from an earlier model); such a symbol runs ``warm_iter``
            iterations instead of ``n_iter``. A start of other shapes is ignored (the symbol
            starts cold). The start is part of the fit key.

        Returns
        -------
        self : HMMBank
        """
        self._check_hyperparameters()
        X = _check_frames(X, "X")
        lengths = _check_lengths(lengths, X.shape[0])
        symbols = _check_symbols(symbols, lengths.shape[0])
        n_symbols = int(symbols.max()) + 1
        ends = np.cumsum(lengths)
        starts = ends - lengths
        seeds = symbol_seeds(self.random_state, n_symbols)
        members = [np.flatnonzero(symbols == k) for k in range(n_symbols)]
        if warm_start is not None and len(warm_start) != n_symbols:
            raise ValueError(f"warm_start has {len(warm_start)} entries for {n_symbols} symbols")
        # A symbol fitted before from the same inputs is reused; only the others are
        # warm-started (their key then names the start too).
        keys_list = [
            self._fit_key(X, starts[rows], ends[rows], seeds[k]) for k, rows in enumerate(members)
        ]
        begin: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None] = []
        for k, rows in enumerate(members):
            start = None
            if warm_start is not None and not (reuse is not None and keys_list[k] in reuse):
                start = start_arrays(warm_start[k], self._used_states(lengths[rows]), X.shape[1])
            if start is not None:
                keys_list[k] = self._fit_key(X, starts[rows], ends[rows], seeds[k], start)
            begin.append(start)
        keys = tuple(keys_list)
        fits: list[_SymbolFit | None] = [None] * n_symbols
        for k, key in enumerate(keys):
            if reuse is not None and key in reuse:
                fits[k] = _SymbolFit.reused(reuse[key], self._used_states(lengths[members[k]]))
                begin[k] = None
        reused = np.array([f is not None for f in fits])
        n_done = int(reused.sum())
        if n_done:
            log.info("reusing the fitted HMMs of %d of %d symbols", n_done, n_symbols)
        if on_symbol is not None:
            on_symbol(n_done, n_symbols)

        import joblib  # type: ignore[import-untyped]

        from app.learning._hmm_fit import fit_symbol

        def tasks() -> Iterator[Any]:
            for k in range(n_symbols):
                if reused[k]:
                    continue
                rows = members[k]
                X_k = np.concatenate([X[starts[i] : ends[i]] for i in rows])
                yield joblib.delayed(fit_symbol)(
                    k,
                    X_k,
                    lengths[rows],
                    n_states=self.n_states,
                    topology=self.topology,
                    n_iter=self.n_iter if begin[k] is None else self.warm_iter,
                    tol=self.tol,
                    min_covar=self.min_covar,
                    seed=seeds[k],
                    start=begin[k],
                )

        if n_done < n_symbols:  # (no cluster connection when everything is reused)
            for k, fit in run_fits(
                tasks(),
                n_symbols - n_done,
                n_jobs=self.n_jobs,
                scheduler_address=self.scheduler_address,
                progress=self.progress,
            ):
                fits[k] = fit
                n_done += 1
                if on_symbol is not None:
                    on_symbol(n_done, n_symbols)
        done = [f for f in fits if f is not None]
        if len(done) != n_symbols:  # a backend that dropped results; should not happen
            missing = [k for k, f in enumerate(fits) if f is None]
            raise RuntimeError(f"no fit came back for symbols {missing[:10]}")
        if isinstance(reuse, MutableMapping):
            for k in np.flatnonzero(~reused).tolist():
                reuse[keys[k]] = done[k].parameters()

        n_states, n_features = self.n_states, X.shape[1]
        self.startprob_ = np.zeros((n_symbols, n_states))
        self.transmat_ = np.zeros((n_symbols, n_states, n_states))
        self.means_ = np.zeros((n_symbols, n_states, n_features))
        self.covars_ = np.ones((n_symbols, n_states, n_features))
        for k, f in enumerate(done):
            n = f.startprob.shape[0]
            self.startprob_[k, :n] = f.startprob
            self.transmat_[k, :n, :n] = f.transmat
            # Padding states: no way in (startprob 0, zero columns), a self-loop keeps rows
            # stochastic; mean 0 and unit variance keep their densities finite.
            self.transmat_[k, np.arange(n, n_states), np.arange(n, n_states)] = 1.0
            self.means_[k, :n] = f.means
            self.covars_[k, :n] = f.covars
        self.n_states_ = np.array([f.startprob.shape[0] for f in done], dtype=np.int64)
        self.fit_seconds_ = np.array([f.seconds for f in done])
        self.n_iter_ = np.array([f.history.shape[0] for f in done], dtype=np.int64)
        self.log_likelihoods_ = tuple(f.history for f in done)
        self.fit_keys_ = keys
        self.reused_ = reused
        self.warm_started_ = np.array([b is not None for b in begin], dtype=bool)
        self.n_symbols_, self.n_features_ = n_symbols, n_features
        n_padded = int(np.sum(self.n_states_ < n_states))
        if n_padded:
            log.info(
                "%d of %d symbols have sequences shorter than %d frames and use fewer states",
                n_padded,
                n_symbols,
                n_states,
            )
        self._prepare()
        return self

    def _used_states(self, lengths: np.ndarray) -> int:
        """States a symbol uses: ``n_states``, fewer when its shortest sequence is shorter."""
        return min(self.n_states, max(2, int(lengths.min())))

    def _fit_key(
        self,
        X: np.ndarray,
        starts: np.ndarray,
        ends: np.ndarray,
        seed: int,
        start: tuple[np.ndarray, ...] | None = None,
    ) -> str:
        """SHA-256 of one symbol's fit inputs: hyperparameters, versions, lengths and frames,
        and the parameters it starts from when warm-started.

        The seed only enters `_initial_parameters` for a state chunk that no frame falls in;
        otherwise it is left out, so a symbol that changes index keeps its key.
        """
        lengths = ends - starts
        n = self._used_states(lengths)
        header = {
            "algorithm": _FIT_ALGORITHM_VERSION,
            "hmmlearn": version("hmmlearn"),
            "numpy": np.__version__,
            "n_states": int(self.n_states),
            "covariance_type": self.covariance_type,
            "topology": self.topology,
            "n_iter": int(self.n_iter),
            "tol": float(self.tol),
            "min_covar": float(self.min_covar),
            "n_features": int(X.shape[1]),
            "lengths": lengths.tolist(),
            "seed": seed if _has_empty_chunk(lengths, n) else None,
        }
        if start is not None:
            header["n_iter"] = int(self.warm_iter)
            header["warm"] = True
        digest = hashlib.sha256(json.dumps(header, sort_keys=True).encode())
        for a, e in zip(starts, ends, strict=True):
            digest.update(X[a:e].data)  # X is C-contiguous float64: rows in order
        for array in start or ():
            digest.update(np.ascontiguousarray(array, dtype=np.float64).data)
        return digest.hexdigest()

    def symbol_parameters(self, symbol: int) -> dict[str, np.ndarray]:
        """Symbol ``symbol``'s fitted parameters without padding states (an entry of ``reuse``).

        Returns ``startprob`` (n,), ``transmat`` (n, n), ``means`` and ``covars``
        (n, n_features), with n = ``n_states_[symbol]``.
        """
        self._check_fitted()
        if not 0 <= symbol < self.n_symbols_:
            raise ValueError(f"symbol must be in 0..{self.n_symbols_ - 1} (got {symbol})")
        n = int(self.n_states_[symbol])
        return {
            "startprob": self.startprob_[symbol, :n].copy(),
            "transmat": self.transmat_[symbol, :n, :n].copy(),
            "means": self.means_[symbol, :n].copy(),
            "covars": self.covars_[symbol, :n].copy(),
        }

    def _check_hyperparameters(self) -> None:
        if not (isinstance(self.n_states, int | np.integer) and self.n_states >= 1):
            raise ValueError(f"n_states must be a positive int (got {self.n_states!r})")
        if self.covariance_type not in COVARIANCE_TYPES:
            raise ValueError(
                f"covariance_type must be one of {sorted(COVARIANCE_TYPES)} "
                f"(got {self.covariance_type!r})"
            )
        if self.topology not in TOPOLOGIES:
            raise ValueError(
                f"topology must be one of {sorted(TOPOLOGIES)} (got {self.topology!r})"
            )
        if not self.min_covar > 0:
            raise ValueError(f"min_covar must be > 0 (got {self.min_covar!r})")
        if not (isinstance(self.n_iter, int | np.integer) and self.n_iter >= 1):
            raise ValueError(f"n_iter must be a positive int (got {self.n_iter!r})")
        if not (isinstance(self.warm_iter, int | np.integer) and self.warm_iter >= 1):
            raise ValueError(f"warm_iter must be a positive int (got {self.warm_iter!r})")

    # ------------------------------------------------------------------ arrays

    def to_arrays(self, *, prefilter: bool = False) -> dict[str, np.ndarray]:
        """The fitted parameters as plain arrays (the input of `from_arrays`).

        With ``prefilter``, also the prefilter's float32 weights (``prefilter_weights``), so
        that a bank loaded from memory-mapped arrays shares them too instead of building a
        private copy (about 12 bytes per state and feature).
        """
        self._check_fitted()
        arrays = {
            "startprob": self.startprob_.copy(),
            "transmat": self.transmat_.copy(),
            "means": self.means_.copy(),
            "covars": self.covars_.copy(),
            "n_states": self.n_states_.copy(),
            "fit_seconds": self.fit_seconds_.copy(),
        }
        if prefilter:
            arrays["prefilter_weights"] = np.array(self._prefilter_weights_built())
        return arrays

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, ArrayLike], **hyper: Any) -> HMMBank:
        """Build a fitted bank from arrays.

        Parameters
        ----------
        arrays : dict
            ``startprob`` (n_symbols, n_states), ``transmat`` (n_symbols, n_states, n_states),
            ``means`` and ``covars`` (n_symbols, n_states, n_features); optionally ``n_states``
            (n_symbols,) states in use per symbol, ``fit_seconds`` (n_symbols,) and
            ``prefilter_weights`` (see `to_arrays`). Arrays of the right dtype are kept, not
            copied (read-only ones included).
        **hyper
            Hyperparameters for ``__init__``; ``n_states`` is taken from the arrays.
        """
        missing = sorted({"startprob", "transmat", "means", "covars"} - set(arrays))
        if missing:
            raise ValueError(f"arrays lack {missing} (got keys {sorted(arrays)})")
        startprob = np.asarray(arrays["startprob"], dtype=np.float64)
        transmat = np.asarray(arrays["transmat"], dtype=np.float64)
        means = np.asarray(arrays["means"], dtype=np.float64)
        covars = np.asarray(arrays["covars"], dtype=np.float64)
        if startprob.ndim != 2 or means.ndim != 3:
            raise ValueError(
                f"startprob must be 2-D and means 3-D (got shapes {startprob.shape}, {means.shape})"
            )
        n_symbols, n_states = startprob.shape
        n_features = means.shape[2]
        expected = {
            "transmat": (transmat.shape, (n_symbols, n_states, n_states)),
            "means": (means.shape, (n_symbols, n_states, n_features)),
            "covars": (covars.shape, (n_symbols, n_states, n_features)),
        }
        for name, (got, want) in expected.items():
            if got != want:
                raise ValueError(f"{name} must have shape {want} (got {got})")
        if "n_states" in hyper and hyper["n_states"] != n_states:
            raise ValueError(
                f"n_states={hyper['n_states']} disagrees with the arrays ({n_states} states)"
            )
        hyper["n_states"] = n_states
        _check_distributions(startprob, "startprob")
        _check_distributions(transmat, "transmat")
        if not np.all(np.isfinite(means)):
            raise ValueError(f"means has {np.sum(~np.isfinite(means))} non-finite values")
        if not (np.all(np.isfinite(covars)) and np.all(covars > 0)):
            raise ValueError(
                f"covars must be finite and > 0 (smallest {np.nanmin(covars)!r}, "
                f"{np.sum(~np.isfinite(covars))} non-finite)"
            )
        bank = cls(**hyper)
        bank._check_hyperparameters()
        bank.startprob_, bank.transmat_, bank.means_, bank.covars_ = (
            startprob,
            transmat,
            means,
            covars,
        )
        if "n_states" in arrays:
            used = np.array(arrays["n_states"], dtype=np.int64)
            if used.shape != (n_symbols,) or np.any(used < 1) or np.any(used > n_states):
                raise ValueError(
                    f"arrays['n_states'] must be {n_symbols} ints in 1..{n_states} (got {used})"
                )
        else:
            used = np.full(n_symbols, n_states, dtype=np.int64)
        bank.n_states_ = used
        if "fit_seconds" in arrays:
            bank.fit_seconds_ = np.array(arrays["fit_seconds"], dtype=np.float64)
        else:
            bank.fit_seconds_ = np.full(n_symbols, np.nan)
        bank.n_iter_ = np.zeros(n_symbols, dtype=np.int64)
        bank.log_likelihoods_ = tuple(np.empty(0) for _ in range(n_symbols))
        bank.n_symbols_, bank.n_features_ = n_symbols, n_features
        bank._prepare()
        if "prefilter_weights" in arrays:
            weights = np.asarray(arrays["prefilter_weights"], dtype=np.float32)
            want = (n_states, n_symbols, 2 * n_features + 1)
            if weights.shape != want:
                raise ValueError(f"prefilter_weights must have shape {want} (got {weights.shape})")
            bank._prefilter_weights = weights
        return bank

    def to_hmmlearn(self, symbol: int) -> GaussianHMM:
        """Symbol ``symbol``'s HMM as a hmmlearn model (without padding states)."""
        from hmmlearn.hmm import GaussianHMM

        self._check_fitted()
        if not 0 <= symbol < self.n_symbols_:
            raise ValueError(f"symbol must be in 0..{self.n_symbols_ - 1} (got {symbol})")
        n = int(self.n_states_[symbol])
        model = GaussianHMM(
            n_components=n,
            covariance_type="diag",
            min_covar=self.min_covar,
            n_iter=self.n_iter,
            tol=self.tol,
            params="stmc",
            init_params="",
        )
        model.n_features = self.n_features_
        model.startprob_ = self.startprob_[symbol, :n].copy()
        model.transmat_ = self.transmat_[symbol, :n, :n].copy()
        model.means_ = self.means_[symbol, :n].copy()
        model.covars_ = self.covars_[symbol, :n].copy()
        return model

    # ------------------------------------------------------------------ scoring

    def score(
        self,
        X: ArrayLike,
        *,
        implementation: str = "auto",
        shortlist: int | None = None,
        prefilter_frames: int = PREFILTER_FRAMES,
        prefilter_states: int | None = None,
    ) -> NDArray[np.float64]:
        """Log-likelihood of one clip under every symbol's HMM.

        Parameters
        ----------
        X : array, shape (n_frames, n_features)
        implementation : {"auto", "compiled", "numpy", "hmmlearn"}
            "hmmlearn" loops over hmmlearn models (the reference); the others compute the
            emissions of all symbols as one matrix product and run the forward pass over all
            symbols at once, in numpy or in a numba kernel; "auto" takes the kernel for banks
            of 2048 (symbol, state) pairs or more and numpy below.
        shortlist : int, optional
            Run the forward pass only for the ``shortlist`` symbols that `prefilter` scores
            highest (`shortlist`); the others get -inf. None, or a value >= ``n_symbols_``,
            scores every symbol (the result is then exactly the full scoring).
        prefilter_frames, prefilter_states : int
            The prefilter's ``frames`` and ``states`` (see `prefilter`).

        Returns
        -------
        log_prob : array, shape (n_symbols,)
            ``log P(X | symbol)``, equal to ``to_hmmlearn(symbol).score(X)``; -inf for the
            symbols left out of the shortlist.
        """
        X = self._check_score_input(X)
        lengths = np.array([X.shape[0]])
        if shortlist is None or _check_count(shortlist, "shortlist") >= self.n_symbols_:
            log_prob: NDArray[np.float64] = self._score(X, lengths, implementation)[0]
            return log_prob
        _check_implementation(implementation)
        chosen = np.sort(
            self.shortlist(X, shortlist, frames=prefilter_frames, states=prefilter_states)
        )
        log_prob = np.full(self.n_symbols_, -np.inf)
        log_prob[chosen] = self._score_blocks(
            split_blocks(self._arrays(), chosen), X, lengths, implementation
        )[0]
        return log_prob

    def score_symbols(
        self, X: ArrayLike, symbols: ArrayLike, *, implementation: str = "auto"
    ) -> NDArray[np.float64]:
        """Log-likelihood of one clip under some symbols' HMMs only.

        Parameters
        ----------
        X : array, shape (n_frames, n_features)
        symbols : array of int, shape (n,)
            Symbols to score, in any order (repeats allowed).
        implementation : {"auto", "compiled", "numpy", "hmmlearn"}

        Returns
        -------
        log_prob : array, shape (n,)
            ``score(X)[symbols]`` (equal up to rounding: the emission product is another
            matrix's).
        """
        X = self._check_score_input(X)
        _check_implementation(implementation)
        symbols = np.atleast_1d(np.asarray(symbols))
        if symbols.ndim != 1 or symbols.size == 0 or not np.issubdtype(symbols.dtype, np.integer):
            raise ValueError(
                f"symbols must be a non-empty 1-D array of ints (got {symbols.dtype} "
                f"of shape {symbols.shape})"
            )
        if np.any(symbols < 0) or np.any(symbols >= self.n_symbols_):
            raise ValueError(
                f"symbols must be in 0..{self.n_symbols_ - 1} "
                f"(got {symbols[(symbols < 0) | (symbols >= self.n_symbols_)][:10].tolist()})"
            )
        unique, inverse = np.unique(symbols, return_inverse=True)
        log_prob = self._score_blocks(
            split_blocks(self._arrays(), unique), X, np.array([X.shape[0]]), implementation
        )[0]
        scored: NDArray[np.float64] = log_prob[inverse]
        return scored

    def prefilter(
        self, X: ArrayLike, *, frames: int = PREFILTER_FRAMES, states: int | None = None
    ) -> NDArray[np.float64]:
        """A cheap score per symbol for one clip: its best emission path, transitions ignored.

        For a left-to-right bank (no transition to an earlier state) the score of a symbol is
        the largest mean over the looked-at frames of ``log b_q(x_t)`` over every
        non-decreasing state sequence ``q`` that starts in a possible first state; for other
        banks, the mean over those frames of the best state's ``log b_j(x_t)``. Every path of
        positive probability is such a sequence and the transition probabilities are <= 1,
        so over all frames ``n_frames * prefilter(X) >= log P(X | symbol)``: the score is an
        upper bound of the per-frame log-likelihood that ignores what the transitions cost.
        It costs one matrix product over the looked-at frames and a running maximum over the
        states, instead of a log-space forward pass over every frame; the product reads every
        state's parameters, so its cost grows with the states per symbol.

        Parameters
        ----------
        X : array, shape (n_frames, n_features)
        frames : int
            Evenly spaced frames to look at (the first and last among them); every frame when
            the clip has no more.
        states : int, optional
            For a left-to-right bank, score each symbol with its states merged into this many
            consecutive groups (one Gaussian per group, moment-matched, weighting each state by
            its expected stay ``1 / (1 - a_jj)``, at most 20 frames): about ``states /
            n_states`` of the cost, no longer a bound but an approximation of it. None (or
            ``states >= n_states``, or a bank that is not left-to-right) keeps every state.

        Returns
        -------
        scores : array, shape (n_symbols,)
            Higher means more worth a full forward pass.
        """
        X = self._check_score_input(X)
        frames = _check_count(frames, "frames")
        if states is not None and _check_count(states, "states") < self.n_states and self._monotone:
            if states not in self._merged:
                with _LAZY_BUILD:  # concurrent first calls (a server's threads) build it once
                    if states not in self._merged:
                        self._merged[states] = _merged_states(self, states)
            return self._merged[states].prefilter(X, frames=frames)
        n_frames = X.shape[0]
        rows = np.unique(np.linspace(0, n_frames - 1, min(frames, n_frames)).round().astype(int))
        z = frame_features(X[rows]).astype(np.float32)
        weights = self._prefilter_weights_built()
        start_bias, padding = self._prefilter_masks_built()
        out = np.empty(self.n_symbols_)

        def run(block: slice) -> None:
            out[block] = best_path(
                weights[:, block], start_bias[:, block], padding[:, block], self._monotone, z
            )

        each_block(run, symbol_ranges(self.n_symbols_))
        return out

    def _prefilter_masks_built(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """`prefilter`'s (start_bias, padding), (n_states, n_symbols) float32, built once: 0 for
        a state in use (and, in start_bias, a possible first state), -inf otherwise."""
        if self._prefilter_masks is None:
            with _LAZY_BUILD:
                if self._prefilter_masks is None:
                    in_use = np.arange(self.n_states)[:, None] < self.n_states_
                    padding = np.where(in_use, 0.0, -np.inf).astype(np.float32)
                    can_start = self.startprob_.T > 0
                    start_bias = np.where(can_start, padding, -np.inf).astype(np.float32)
                    self._prefilter_masks = (start_bias, padding)
        return self._prefilter_masks

    def _prefilter_weights_built(self) -> NDArray[np.float32]:
        """`prefilter`'s weights, built on first use (only large banks need them)."""
        if self._prefilter_weights is None:
            with _LAZY_BUILD:  # checked again inside: another thread may have just built it
                if self._prefilter_weights is None:
                    weights = np.empty(
                        (self.n_states, self.n_symbols_, 2 * self.n_features_ + 1), np.float32
                    )
                    for block in symbol_ranges(self.n_symbols_, at_most=1024):
                        weights[:, block] = emission_weights(
                            self.means_[block], self.covars_[block]
                        )
                    self._prefilter_weights = weights
        return self._prefilter_weights

    def shortlist(
        self, X: ArrayLike, n: int, *, frames: int = PREFILTER_FRAMES, states: int | None = None
    ) -> NDArray[np.int64]:
        """The ``n`` symbols that `prefilter` scores highest for one clip, best first.

        Parameters
        ----------
        X : array, shape (n_frames, n_features)
        n : int
            Symbols to keep; every symbol when ``n >= n_symbols_``.
        frames, states
            The prefilter's (see `prefilter`).

        Returns
        -------
        symbols : array of int, shape (min(n, n_symbols),)
            Ties keep the lower index first.
        """
        n = _check_count(n, "n")
        scores = self.prefilter(X, frames=frames, states=states)
        if n >= scores.shape[0]:
            return np.argsort(-scores, kind="stable")
        kept = np.argpartition(-scores, n - 1)[:n]
        # argpartition splits ties at the boundary arbitrarily: take every tied symbol, then
        # the stable order decides.
        threshold = scores[kept].min()
        kept = np.flatnonzero(scores >= threshold)
        best: NDArray[np.int64] = kept[np.argsort(-scores[kept], kind="stable")][:n]
        return best

    def score_many(
        self, X: ArrayLike, lengths: ArrayLike, *, implementation: str = "auto"
    ) -> NDArray[np.float64]:
        """Log-likelihood of each of several clips under every symbol.

        Parameters
        ----------
        X : array, shape (n_frames_total, n_features)
            Concatenated clips.
        lengths : array of int, shape (n_sequences,)
        implementation : {"auto", "compiled", "numpy", "hmmlearn"}

        Returns
        -------
        log_prob : array, shape (n_sequences, n_symbols)
        """
        X = self._check_score_input(X)
        lengths = _check_lengths(lengths, X.shape[0])
        return self._score(X, lengths, implementation)

    def _score(self, X: np.ndarray, lengths: np.ndarray, implementation: str) -> np.ndarray:
        _check_implementation(implementation)
        if self._blocks is None:  # built on the first full scoring (not by a shortlist's)
            with _LAZY_BUILD:
                if self._blocks is None:
                    self._blocks = split_blocks(self._arrays(), np.arange(self.n_symbols_))
        return self._score_blocks(self._blocks, X, lengths, implementation)

    def _score_blocks(
        self, blocks: list[Block], X: np.ndarray, lengths: np.ndarray, implementation: str
    ) -> np.ndarray:
        """Forward pass of the symbols of ``blocks``: (n_sequences, blocks[-1].stop)."""
        if implementation == "auto":  # by the bank's size: a shortlist of a large bank too
            large = self.n_symbols_ * self.n_states >= _COMPILED_FROM_STATES
            implementation = "compiled" if large else "numpy"
        ends = np.cumsum(lengths)
        if implementation == "hmmlearn":
            return self._score_hmmlearn(blocks, X, ends - lengths, ends)
        return SCORERS[implementation](blocks, self._banded, X, ends - lengths, ends)

    def _score_hmmlearn(
        self, blocks: list[Block], X: np.ndarray, starts: np.ndarray, ends: np.ndarray
    ) -> np.ndarray:
        """The reference: hmmlearn's own ``score`` per symbol and sequence."""
        if self._hmmlearn_models is None:
            self._hmmlearn_models = [self.to_hmmlearn(k) for k in range(self.n_symbols_)]
        symbols = np.concatenate([block.symbols for block in blocks])
        out = np.empty((starts.shape[0], symbols.shape[0]))
        for q, (a, e) in enumerate(zip(starts, ends, strict=True)):
            for i, k in enumerate(symbols.tolist()):
                out[q, i] = self._hmmlearn_models[k].score(X[a:e])
        return out

    def _arrays(self) -> BankArrays:
        return BankArrays(
            self.startprob_, self.transmat_, self.means_, self.covars_, self.n_states_
        )

    def _check_score_input(self, X: ArrayLike) -> np.ndarray:
        self._check_fitted()
        X = _check_frames(X, "X")
        if X.shape[1] != self.n_features_:
            raise ValueError(
                f"X has {X.shape[1]} features but the bank was fit with {self.n_features_}"
            )
        return X

    def _check_fitted(self) -> None:
        if not hasattr(self, "means_"):
            raise ValueError("this HMMBank is not fitted: call fit() or from_arrays() first")

    def _prepare(self) -> None:
        """Note the transition structure; the scoring parameters are built on first use.

        For scoring, the symbols are split in a few contiguous blocks (one per core; scored in
        parallel) and each block is stored state-major, state ``j`` of its symbol ``s`` at
        ``j * n_block + s``, so that the forward pass runs over contiguous symbols.
        """
        n_states = self.startprob_.shape[1]
        idx = np.arange(n_states)
        band = np.zeros((n_states, n_states), dtype=bool)
        band[idx, idx] = True
        band[idx[:-1], idx[1:]] = True
        self._banded = bool(np.all(self.transmat_[:, ~band] == 0.0))
        # No transition to an earlier state (left-to-right, with or without skips): every path
        # of positive probability is a non-decreasing state sequence (used by `prefilter`).
        below = np.tril_indices(n_states, -1)
        self._monotone = bool(np.all(self.transmat_[:, below[0], below[1]] == 0.0))
        self._blocks = None
        self._hmmlearn_models = None
        self._prefilter_weights = None
        self._prefilter_masks = None
        self._merged: dict[int, HMMBank] = {}  # prefilter(states=k)'s banks, made on first use


def _merged_states(bank: HMMBank, n_groups: int) -> HMMBank:
    """A left-to-right bank whose symbol k has bank's states of symbol k merged into
    ``min(n_groups, n_states_[k])`` consecutive groups (for `HMMBank.prefilter`).

    Each group is one Gaussian with the mean and variance of its states' mixture, each state
    weighted by its expected stay 1 / (1 - a_jj) (at most 20 frames; the absorbing last state
    gets 20). Its transitions only keep the order (stay or move on, 1/2 each).
    """
    n_symbols, n_states, n_features = bank.means_.shape
    idx = np.arange(n_states)
    stay = bank.transmat_[:, idx, idx]
    weight = 1.0 / np.maximum(1.0 - stay, 0.05)
    used = np.minimum(bank.n_states_, n_groups)
    # Group of each state: state j of a symbol with n used states and g groups is in group
    # floor(j * g / n); padding states get weight 0.
    in_use = idx[None, :] < bank.n_states_[:, None]
    group = np.where(in_use, (idx[None, :] * used[:, None]) // bank.n_states_[:, None], 0)
    weight = np.where(in_use, weight, 0.0)
    one_hot = (group[:, :, None] == np.arange(n_groups)[None, None, :]) * weight[:, :, None]
    total = one_hot.sum(axis=1)  # (n_symbols, n_groups)
    share = one_hot / np.where(total > 0, total, 1.0)[:, None, :]  # (n_symbols, n_states, g)
    means = np.einsum("sjg,sjf->sgf", share, bank.means_)
    second = np.einsum("sjg,sjf->sgf", share, bank.covars_ + bank.means_**2)
    covars = np.maximum(second - means**2, bank.min_covar)
    empty = total == 0
    means[empty], covars[empty] = 0.0, 1.0  # padding groups, as in `fit`
    startprob = np.zeros((n_symbols, n_groups))
    np.add.at(
        startprob,
        (np.repeat(np.arange(n_symbols), n_states), group.ravel()),
        np.where(idx[None, :] < bank.n_states_[:, None], bank.startprob_, 0.0).ravel(),
    )
    g = np.arange(n_groups)
    transmat = np.zeros((n_symbols, n_groups, n_groups))
    transmat[:, g, g] = 1.0
    moves = g[None, :-1] < (used[:, None] - 1)  # (n_symbols, n_groups - 1)
    transmat[:, g[:-1], g[:-1]] = np.where(moves, 0.5, 1.0)
    transmat[:, g[:-1], g[1:]] = np.where(moves, 0.5, 0.0)
    return HMMBank.from_arrays(
        {
            "startprob": startprob,
            "transmat": transmat,
            "means": means,
            "covars": covars,
            "n_states": used,
        },
        min_covar=bank.min_covar,
    )


__all__: Sequence[str] = (
    "COVARIANCE_TYPES",
    "IMPLEMENTATIONS",
    "PREFILTER_FRAMES",
    "TOPOLOGIES",
    "HMMBank",
)
