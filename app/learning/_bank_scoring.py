"""How an `HMMBank` scores clips: stacked Gaussian weights, blocks of symbols, two backends.

The Gaussian log-densities of all states of all symbols are one BLAS matrix product of
``[x**2, x, 1]`` with stacked weights (`emission_weights`); the forward pass then runs over all
symbols of a block at once, in numpy (`_forward_numpy`) or in a numba kernel
(`app.learning._kernels`). Blocks of symbols are scored in parallel threads, BLAS held to one
thread meanwhile. `best_path` is the prefilter's emission-only score. Plain numpy, on the
bank's arrays (`BankArrays`); the bank (`hmm_bank`) is the only caller, and keeps the
hmmlearn reference loop itself.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from threadpoolctl import ThreadpoolController  # type: ignore[import-untyped]

# Emissions are computed for at most this many (frame, state) cells at a time (64 MB): a
# 10 s clip against 2000 symbols is one matrix product (chunks re-read all the weights).
_CHUNK_CELLS = 1 << 23
# Blocks of fewer symbols are not worth a thread.
_MIN_BLOCK_SYMBOLS = 64
_BUFFERS = threading.local()
_LOG_2PI = float(np.log(2.0 * np.pi))


@dataclass(frozen=True)
class BankArrays:
    """The fitted arrays of a bank that scoring reads (see `HMMBank`'s attributes)."""

    startprob: np.ndarray  # (n_symbols, n_states)
    transmat: np.ndarray  # (n_symbols, n_states, n_states)
    means: np.ndarray  # (n_symbols, n_states, n_features)
    covars: np.ndarray  # (n_symbols, n_states, n_features)
    n_states: np.ndarray  # (n_symbols,): states in use


@dataclass(frozen=True)
class Block:
    """Scoring parameters of some symbols, state-major (j, s); output columns ``start:stop``."""

    start: int
    stop: int
    symbols: np.ndarray  # (n_block,): the bank's index of each symbol of the block
    w_t: np.ndarray  # (n_states * n_block, 2F + 1): log b = [x**2, x, 1] @ w_t.T
    log_startprob: np.ndarray  # (n_states, n_block)
    log_stay: np.ndarray  # (n_states, n_block): log transmat[s, j, j]
    log_next: np.ndarray  # (n_states, n_block): log transmat[s, j - 1, j]; row 0 -inf
    log_transmat: np.ndarray  # (n_states, n_states, n_block): log transmat[s, j, k]
    padding: np.ndarray  # (n_states, n_block): 0 for a state in use, -inf for padding

    @classmethod
    def build(cls, bank: BankArrays, symbols: np.ndarray, start: int) -> Block:
        """The block of ``symbols``, the first of them at output column ``start``."""
        w_t = emission_weights(bank.means[symbols], bank.covars[symbols])
        n_states, n_block = w_t.shape[:2]
        idx = np.arange(n_states)
        with np.errstate(divide="ignore"):  # log(0) = -inf: impossible starts and transitions
            log_startprob = np.log(bank.startprob[symbols])
            log_transmat = np.log(bank.transmat[symbols])
        log_next = np.full((n_states, n_block), -np.inf)
        log_next[1:] = log_transmat[:, idx[:-1], idx[1:]].T
        padding = np.where(idx[:, None] < bank.n_states[symbols][None, :], 0.0, -np.inf)
        return cls(
            start=start,
            stop=start + n_block,
            symbols=np.asarray(symbols, dtype=np.int64),
            w_t=w_t.reshape(n_states * n_block, -1),
            log_startprob=np.ascontiguousarray(log_startprob.T),
            log_stay=np.ascontiguousarray(log_transmat[:, idx, idx].T),
            log_next=log_next,
            log_transmat=np.ascontiguousarray(np.moveaxis(log_transmat, 0, -1)),
            padding=padding,
        )


def emission_weights(means: np.ndarray, covars: np.ndarray) -> NDArray[np.float64]:
    """Stacked Gaussian weights, state-major: (n_states, n_symbols, 2 * n_features + 1).

    For diagonal Gaussians (Rabiner 1989 eq. 49 with diagonal U)
    ``log N(x; m, v) = sum_d [-x_d^2 / (2 v_d) + x_d m_d / v_d]
    - (sum_d m_d^2 / v_d + sum_d log v_d + F log 2 pi) / 2``, i.e. ``[x**2, x, 1] @ w``
    with one row ``w[j, s]`` per (state, symbol).
    """
    n_symbols, n_states, n_features = means.shape
    precision = 1.0 / covars
    const = -0.5 * (
        np.sum(means**2 * precision, axis=2)
        + np.sum(np.log(covars), axis=2)
        + n_features * _LOG_2PI
    )
    w = np.empty((n_states, n_symbols, 2 * n_features + 1))
    w[:, :, :n_features] = np.swapaxes(-0.5 * precision, 0, 1)
    w[:, :, n_features : 2 * n_features] = np.swapaxes(means * precision, 0, 1)
    w[:, :, -1] = const.T
    return w


def split_blocks(bank: BankArrays, symbols: np.ndarray) -> list[Block]:
    """``symbols`` in a few contiguous blocks, one per core (fewer for small sets)."""
    return [
        Block.build(bank, symbols[block], int(block.start))
        for block in symbol_ranges(symbols.shape[0])
    ]


def symbol_ranges(n_symbols: int, at_most: int | None = None) -> list[slice]:
    """``0..n_symbols`` in contiguous ranges: one per core (fewer for small sets), or of at
    most ``at_most`` symbols each."""
    if at_most is None:
        n_blocks = max(1, min(_n_cpus(), n_symbols // _MIN_BLOCK_SYMBOLS))
    else:
        n_blocks = max(1, -(-n_symbols // at_most))
    edges = np.linspace(0, n_symbols, n_blocks + 1).round().astype(int)
    return [slice(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:], strict=True)]


def frame_features(X: np.ndarray) -> np.ndarray:
    """``[X**2, X, 1]``, shape (n_frames, 2 n_features + 1)."""
    z = np.empty((X.shape[0], 2 * X.shape[1] + 1))
    np.square(X, out=z[:, : X.shape[1]])
    z[:, X.shape[1] : -1] = X
    z[:, -1] = 1.0
    return z


def _frame_chunks(block: Block, start: int, end: int) -> Iterator[tuple[int, int]]:
    """Frame ranges of one sequence whose emission block fits the chunk budget."""
    size = max(1, _CHUNK_CELLS // block.w_t.shape[0])
    for first in range(start, end, size):
        yield first, min(first + size, end)


def _emissions(block: Block, z: np.ndarray) -> np.ndarray:
    """Log-densities of all states of a block of symbols: (n_frames, n_states * n_block).

    One BLAS gemm, ~97 % of the arithmetic of scoring. The output buffer is reused per thread:
    a fresh one of tens of MB costs more in page faults than the product itself.
    """
    n_cells = z.shape[0] * block.w_t.shape[0]
    buffer = getattr(_BUFFERS, "emissions", None)
    if buffer is None or buffer.size < n_cells:
        buffer = _BUFFERS.emissions = np.empty(n_cells)
    out = buffer[:n_cells].reshape(z.shape[0], block.w_t.shape[0])
    np.dot(z, block.w_t.T, out=out)
    return out


def _score_numpy(
    blocks: list[Block], banded: bool, X: np.ndarray, starts: np.ndarray, ends: np.ndarray
) -> np.ndarray:
    z = frame_features(X)
    out = np.empty((starts.shape[0], blocks[-1].stop))
    for block in blocks:
        out[:, block.start : block.stop] = _forward_numpy(block, banded, z, starts, ends)
    return out


def _forward_numpy(
    block: Block, banded: bool, z: np.ndarray, starts: np.ndarray, ends: np.ndarray
) -> np.ndarray:
    """Log-space forward pass (Rabiner 1989 eq. 19-21) vectorised over a block of symbols.

    Returns log P(sequence | symbol), shape (n_sequences, n_block).
    """
    n_states, n_block = block.log_startprob.shape
    out = np.empty((starts.shape[0], n_block))
    log_next = block.log_next[1:]
    for q, (start, end) in enumerate(zip(starts, ends, strict=True)):
        log_alpha = block.log_startprob
        for a, e in _frame_chunks(block, start, end):
            log_b = _emissions(block, z[a:e]).reshape(e - a, n_states, n_block)
            for t in range(e - a):
                if a + t == start:
                    log_alpha = block.log_startprob + log_b[t]
                    continue
                if banded:
                    stay = log_alpha + block.log_stay
                    stay[1:] = np.logaddexp(stay[1:], log_alpha[:-1] + log_next)
                    log_alpha = stay
                else:
                    log_alpha = _logsumexp(log_alpha[:, None, :] + block.log_transmat, axis=0)
                log_alpha += log_b[t]
        out[q] = _logsumexp(log_alpha, axis=0)
    return out


def _logsumexp(a: np.ndarray, axis: int) -> np.ndarray:
    """log(sum(exp(a))) along axis; all -inf gives -inf (a state or symbol out of reach)."""
    top = np.max(a, axis=axis, keepdims=True)
    top[~np.isfinite(top)] = 0.0
    with np.errstate(divide="ignore"):  # log(0) = -inf is the right answer there
        out: np.ndarray = np.log(np.sum(np.exp(a - top), axis=axis)) + np.squeeze(top, axis=axis)
    return out


def best_path(
    w: NDArray[np.float32],
    start_bias: NDArray[np.float32],
    padding: NDArray[np.float32],
    monotone: bool,
    z: NDArray[np.float32],
) -> NDArray[np.float64]:
    """Per symbol, the mean over the rows of ``z`` of the best emission path.

    ``w`` is the symbols' emission weights in float32, (n_states, n_block, 2F + 1) (a ranking
    needs no more; half the memory traffic of the product, which is most of the cost).
    ``monotone``: the path may only stay or move to a later state (a running maximum over the
    states between frames), starting where ``start_bias`` is finite; otherwise any state at
    any frame. ``padding`` (n_states, n_block) is -inf for padding states, never on a path.
    Returns shape (n_block,).
    """
    n_states, n_block = padding.shape
    size = max(1, _CHUNK_CELLS // (n_states * n_block))
    path = np.empty((n_states, n_block), dtype=np.float32)
    total = np.zeros(n_block, dtype=np.float32)
    for a in range(0, z.shape[0], size):
        # One product per state, frames first: (n_states, n_frames, n_block), so a frame's
        # scores are contiguous rows. 1.6x less CPU than one product over the block stacked
        # (n_states * n_block, 2F + 1) with the frames last, the layout before.
        log_b = np.matmul(z[a : a + size], w.transpose(0, 2, 1))
        for t in range(log_b.shape[1]):
            frame = log_b[:, t]
            if not monotone:
                total += (frame + padding).max(axis=0)
            elif a + t == 0:
                np.add(frame, start_bias, out=path)
            else:
                # Running maximum over the states, row by row: np.maximum.accumulate along
                # axis 0 was 5x slower than these contiguous row operations.
                for j in range(1, n_states):
                    np.maximum(path[j], path[j - 1], out=path[j])
                path += frame
                path += padding
    if monotone:
        total = path.max(axis=0)
    scores: NDArray[np.float64] = total.astype(np.float64) / z.shape[0]
    return scores


def _score_compiled(
    blocks: list[Block], banded: bool, X: np.ndarray, starts: np.ndarray, ends: np.ndarray
) -> np.ndarray:
    """Emissions by BLAS, forward pass in a numba kernel; one thread per block of symbols.

    With several blocks BLAS is held to one thread for the call (process-wide, through
    threadpoolctl): the blocks already use every core, and OpenBLAS threads spinning next to
    the kernels on a shared 2-core machine made the whole call 1.5-2x slower.
    """
    z = frame_features(X)
    out = np.empty((starts.shape[0], blocks[-1].stop))

    def run(block: Block) -> None:
        out[:, block.start : block.stop] = _forward_compiled(block, banded, z, starts, ends)

    each_block(run, blocks)
    return out


def each_block(run: Callable[[Any], None], blocks: Sequence[Any]) -> None:
    """``run`` on every block, in the scoring threads when there are several."""
    if len(blocks) == 1:
        run(blocks[0])
        return
    with _BLAS_LIMIT:
        list(_executor().map(run, blocks))  # list(): re-raises a block's exception


def _forward_compiled(
    block: Block, banded: bool, z: np.ndarray, starts: np.ndarray, ends: np.ndarray
) -> np.ndarray:
    from app.learning import _kernels  # numba compiles (or loads its cache) on first use

    n_states, n_block = block.log_startprob.shape
    out = np.empty((starts.shape[0], n_block))
    log_alpha = np.full((n_states + 1, n_block), -np.inf)  # row 0: see _kernels.forward_log
    for q, (start, end) in enumerate(zip(starts, ends, strict=True)):
        for a, e in _frame_chunks(block, start, end):
            _kernels.forward_log(
                _emissions(block, z[a:e]),
                log_alpha,
                a == start,
                block.log_startprob,
                block.log_stay,
                block.log_next,
                block.log_transmat,
                banded,
            )
        out[q] = _kernels.logsumexp_states(log_alpha[1:])
    return out


def _n_cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


_EXECUTORS: dict[int, ThreadPoolExecutor] = {}


def _executor() -> ThreadPoolExecutor:
    """The scoring thread pool of this process (threads do not survive a fork: one per pid)."""
    pid = os.getpid()
    if pid not in _EXECUTORS:
        _EXECUTORS[pid] = ThreadPoolExecutor(max_workers=_n_cpus(), thread_name_prefix="hmm-bank")
    return _EXECUTORS[pid]


class _SingleThreadedBlas:
    """Hold BLAS at one thread while any scoring call needs it (reference counted).

    threadpoolctl's limit is process-wide; nested or concurrent scoring calls must not restore
    the original thread count while another one is still running.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._users = 0
        self._controller: ThreadpoolController | None = None  # finding the libraries: ~3 ms
        self._limit: Any = None

    def __enter__(self) -> None:
        with self._lock:
            if self._users == 0:
                if self._controller is None:
                    from threadpoolctl import ThreadpoolController

                    self._controller = ThreadpoolController()
                self._limit = self._controller.limit(limits=1, user_api="blas")
            self._users += 1

    def __exit__(self, *exc: object) -> None:
        with self._lock:
            self._users -= 1
            if self._users == 0:
                self._limit.restore_original_limits()
                self._limit = None


_BLAS_LIMIT = _SingleThreadedBlas()


# Forward pass over ``blocks`` (left-to-right banks: ``banded``) of the sequences
# ``X[starts[q]:ends[q]]``: log P(sequence | symbol), (n_sequences, blocks[-1].stop).
SCORERS: dict[
    str, Callable[[list[Block], bool, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
] = {
    "numpy": _score_numpy,
    "compiled": _score_compiled,
}
