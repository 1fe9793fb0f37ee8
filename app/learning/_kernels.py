"""Compiled kernels: the forward pass that scores clips against a whole bank of HMMs at once,
and the k-best search's bound recursion.

Flat functions over plain arrays (as HL's ``_hmmc``): the caller validates, the kernels only
index. A block of symbols is laid out state-major: state ``j`` of symbol ``s`` is column
``j * n_symbols + s`` of the log-emission block (one matrix product of the features
``[X**2, X, 1]`` with the stacked Gaussian parameters), and the forward variables are an array
of shape (1 + n_states, n_symbols). The innermost loops run over symbols, contiguous in
memory, so LLVM vectorises them.

The pass runs in log space (Rabiner 1989 eq. 19-21 with logs) like hmmlearn's
``_hmmc.forward_log``. A scaled pass in linear space (eq. 91-93) is cheaper but not exact here:
for a clip far from a symbol the forward variables of its states differ by thousands of nats,
and a state whose scaled value underflows to 0 can later carry the mass (on a fitted bank a
first scaled version was off by ~0.5 % of the log-likelihood, up to 29 %). The cost is the
``log(exp(x) + exp(y))`` of every state and frame; libm's scalar ``exp``/``log1p`` cost ~15 ns
a pair, so `_exp_neg` and `_log1p_unit` below are branch-free polynomial versions that
vectorise (~2.5 ns a pair, error < 3e-16 absolute).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, cast

import numpy as np
from llvmlite import ir  # type: ignore[import-untyped]
from numba import njit, types
from numba.extending import intrinsic
from numpy.typing import NDArray

# log(exp(x) + exp(y)) differs from max(x, y) by < exp(-FAR) = 4e-18 when |x - y| > FAR: below
# the rounding of max(x, y) whenever |max(x, y)| > 0.04, so such terms are dropped.
FAR = 40.0

_LOG2E = 1.4426950408889634
_LN2 = 0.6931471805599453
_LN2_HI = 6.93147180369123816490e-01  # ln 2 split for an exact k * ln 2 (fdlibm)
_LN2_LO = 1.90821492927058770002e-10
_SHIFTER = 6755399441055744.0  # 1.5 * 2**52: adding it rounds to an integer kept in the low bits
_SQRT2_M1 = 0.41421356237309503
_MANTISSA = (1 << 52) - 1


# Bit casts between int64 and float64 (LLVM bitcast), for 2**k and for the exponent of x.
@intrinsic
def _f64_from_bits_intrinsic(typingctx: Any, bits: Any) -> Any:
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.bitcast(args[0], ir.DoubleType())

    return types.float64(types.int64), codegen


@intrinsic
def _bits_from_f64_intrinsic(typingctx: Any, x: Any) -> Any:
    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        return builder.bitcast(args[0], ir.IntType(64))

    return types.int64(types.float64), codegen


# numba calls an intrinsic without its typing context argument; tell mypy so.
_f64_from_bits = cast(Callable[[int], float], _f64_from_bits_intrinsic)
_bits_from_f64 = cast(Callable[[float], int], _bits_from_f64_intrinsic)


@njit(inline="always", cache=True, nogil=True, fastmath={"contract"}, error_model="numpy")
def _exp_neg(d: float) -> float:
    """exp(d) for -700 < d <= 0: 2**k exp(r), |r| <= ln 2 / 2, Taylor degree 12 (Estrin)."""
    shifted = d * _LOG2E + _SHIFTER
    k = shifted - _SHIFTER
    r = (d - k * _LN2_HI) - k * _LN2_LO
    r2 = r * r
    r4 = r2 * r2
    q0 = (1.0 + r) + r2 * (0.5 + r * (1.0 / 6.0))
    q1 = (1.0 / 24.0 + r * (1.0 / 120.0)) + r2 * (1.0 / 720.0 + r * (1.0 / 5040.0))
    q2 = (1.0 / 40320.0 + r * (1.0 / 362880.0)) + r2 * (1.0 / 3628800.0 + r * (1.0 / 39916800.0))
    p = (q0 + r4 * q1) + (r4 * r4) * (q2 + r4 * (1.0 / 479001600.0))
    # The low bits of `shifted` hold k; (k + 1023) << 52 is the double 2**k.
    return p * _f64_from_bits((_bits_from_f64(shifted) + 1023) << 52)


@njit(inline="always", cache=True, nogil=True, fastmath={"contract"}, error_model="numpy")
def _log1p_unit(u: float) -> float:
    """log(1 + u) for 0 <= u <= 1: 2 atanh(s) with |s| <= 3 - 2 sqrt(2), series to s**19."""
    big = u > _SQRT2_M1
    # log(1 + u) = log 2 + log((1 + u) / 2) above sqrt(2) - 1 keeps |s| small on both sides.
    # Both sides are computed and one is selected, so the loop vectorises (no branches).
    s = (u - 1.0 if big else u) / (u + 3.0 if big else u + 2.0)
    z = s * s
    z2 = z * z
    z4 = z2 * z2
    a = (1.0 + z * (1.0 / 3.0)) + z2 * (1.0 / 5.0 + z * (1.0 / 7.0))
    b = (1.0 / 9.0 + z * (1.0 / 11.0)) + z2 * (1.0 / 13.0 + z * (1.0 / 15.0))
    c = 1.0 / 17.0 + z * (1.0 / 19.0)
    return 2.0 * s * ((a + z4 * b) + (z4 * z4) * c) + (_LN2 if big else 0.0)


@njit(inline="always", cache=True, nogil=True, fastmath={"contract"}, error_model="numpy")
def _log_pos(x: float) -> float:
    """log(x) for a normal, positive, finite x: exponent * log 2 + log1p(mantissa - 1)."""
    bits = _bits_from_f64(x)
    exponent = (bits >> 52) - 1023
    mantissa = _f64_from_bits((bits & _MANTISSA) | (1023 << 52))
    return exponent * _LN2 + _log1p_unit(mantissa - 1.0)


@njit(inline="always", cache=True, nogil=True, fastmath={"contract"}, error_model="numpy")
def _logaddexp(x: float, y: float) -> float:
    """log(exp(x) + exp(y)); -inf when both are -inf."""
    hi = max(x, y)
    d = min(x, y) - hi  # <= 0, -inf or NaN (both -inf)
    near = d > -FAR
    g = _log1p_unit(_exp_neg(d if near else -FAR))
    return hi + (g if near else 0.0)


# Symbol loops run over unsigned indices: numba then drops its negative-index wraparound,
# without which LLVM does not vectorise them. The forward variables carry one extra leading
# row fixed at -inf (a state before the first one) so that the banded step is one loop without
# branches for every state; with a branch or a separate loop for state 0, LLVM left the main
# loop scalar (4x slower).


@njit(cache=True, nogil=True, fastmath={"contract"}, error_model="numpy")
def _first_frame(
    row: NDArray[np.float64],
    log_alpha: NDArray[np.float64],
    u0: np.uint64,
    u1: np.uint64,
    log_startprob: NDArray[np.float64],
) -> None:
    n_symbols = log_alpha.shape[1]
    for j in range(log_alpha.shape[0]):
        alpha = log_alpha[j]
        if j == 0:
            for s in range(u0, u1):
                alpha[s] = -np.inf
        else:
            start = log_startprob[j - 1]
            emission = row[(j - 1) * n_symbols : j * n_symbols]
            for s in range(u0, u1):
                alpha[s] = start[s] + emission[s]


@njit(cache=True, nogil=True, fastmath={"contract"}, error_model="numpy")
def _block_banded(
    log_b: NDArray[np.float64],
    log_alpha: NDArray[np.float64],
    first: bool,
    u0: np.uint64,
    u1: np.uint64,
    log_startprob: NDArray[np.float64],
    log_stay: NDArray[np.float64],
    log_next: NDArray[np.float64],
) -> None:
    n_states, n_symbols = log_alpha.shape[0] - 1, log_alpha.shape[1]
    if first:
        _first_frame(log_b[0], log_alpha, u0, u1, log_startprob)
    for t in range(1 if first else 0, log_b.shape[0]):
        row = log_b[t]
        # In place from the last state down: state j needs the old values of j and j - 1.
        for j in range(n_states, 0, -1):
            alpha, prev = log_alpha[j], log_alpha[j - 1]
            stay, move = log_stay[j - 1], log_next[j - 1]
            emission = row[(j - 1) * n_symbols : j * n_symbols]
            for s in range(u0, u1):
                alpha[s] = _logaddexp(alpha[s] + stay[s], prev[s] + move[s]) + emission[s]


@njit(cache=True, nogil=True, fastmath={"contract"}, error_model="numpy")
def _block_dense(
    log_b: NDArray[np.float64],
    log_alpha: NDArray[np.float64],
    work: NDArray[np.float64],
    first: bool,
    u0: np.uint64,
    u1: np.uint64,
    log_startprob: NDArray[np.float64],
    log_transmat: NDArray[np.float64],
) -> None:
    n_states, n_symbols = log_alpha.shape[0] - 1, log_alpha.shape[1]
    top = np.empty(n_symbols)
    total = np.empty(n_symbols)
    if first:
        _first_frame(log_b[0], log_alpha, u0, u1, log_startprob)
    for t in range(1 if first else 0, log_b.shape[0]):
        row = log_b[t]
        for k in range(n_states):
            for s in range(u0, u1):
                top[s] = -np.inf
                total[s] = 0.0
            for j in range(n_states):
                alpha, trans = log_alpha[j + 1], log_transmat[j, k]
                for s in range(u0, u1):
                    top[s] = max(top[s], alpha[s] + trans[s])
            for j in range(n_states):
                alpha, trans = log_alpha[j + 1], log_transmat[j, k]
                for s in range(u0, u1):
                    d = alpha[s] + trans[s] - top[s]
                    near = d > -FAR
                    e = _exp_neg(d if near else -FAR)
                    total[s] += e if near else 0.0
            out, emission = work[k], row[k * n_symbols : (k + 1) * n_symbols]
            for s in range(u0, u1):
                reached = top[s] > -np.inf
                log_total = _log_pos(total[s] if reached else 1.0)
                out[s] = (top[s] + log_total if reached else -np.inf) + emission[s]
        for j in range(n_states):
            alpha, out = log_alpha[j + 1], work[j]
            for s in range(u0, u1):
                alpha[s] = out[s]


@njit(cache=True, nogil=True, fastmath={"contract"}, error_model="numpy")
def forward_log(
    log_b: NDArray[np.float64],
    log_alpha: NDArray[np.float64],
    first: bool,
    log_startprob: NDArray[np.float64],
    log_stay: NDArray[np.float64],
    log_next: NDArray[np.float64],
    log_transmat: NDArray[np.float64],
    banded: bool,
) -> None:
    """Advance the log forward variables of every symbol over consecutive frames, in place.

    Parameters
    ----------
    log_b : array, shape (n_frames, n_states * n_symbols)
        Log-emissions, column ``j * n_symbols + s``.
    log_alpha : array, shape (n_states + 1, n_symbols)
        ``log_alpha[1 + j, s]``: forward variable of state j of symbol s after the previous
        frame (ignored when ``first``), updated in place; row 0 is kept at -inf.
    first : bool
        ``log_b[0]`` is the first frame of a sequence.
    log_startprob, log_stay, log_next : arrays, shape (n_states, n_symbols)
        ``log startprob[s, j]``, ``log transmat[s, j, j]`` and ``log transmat[s, j - 1, j]``
        (``log_next[0]`` is -inf).
    log_transmat : array, shape (n_states, n_states, n_symbols)
        ``log transmat[s, j, k]``; read only when ``banded`` is False.
    banded : bool
        Every transition matrix is upper bidiagonal (left-to-right): a step costs O(n_states)
        instead of O(n_states**2).
    """
    n_states, n_symbols = log_alpha.shape[0] - 1, log_alpha.shape[1]
    u0, u1 = np.uint64(0), np.uint64(n_symbols)
    if banded:
        _block_banded(log_b, log_alpha, first, u0, u1, log_startprob, log_stay, log_next)
    else:
        work = np.empty((n_states, n_symbols))
        _block_dense(log_b, log_alpha, work, first, u0, u1, log_startprob, log_transmat)


@njit(cache=True, nogil=True, fastmath={"contract"}, error_model="numpy")
def logsumexp_states(log_alpha: NDArray[np.float64]) -> NDArray[np.float64]:
    """log sum_j exp(log_alpha[j, s]) for each symbol: (n_rows, n_symbols) -> (n_symbols,)."""
    n_states, n_symbols = log_alpha.shape
    top = np.full(n_symbols, -np.inf)
    total = np.zeros(n_symbols)
    for j in range(n_states):
        for s in range(n_symbols):
            top[s] = max(top[s], log_alpha[j, s])
    for j in range(n_states):
        for s in range(n_symbols):
            d = log_alpha[j, s] - top[s]
            near = d > -FAR
            e = _exp_neg(d if near else -FAR)
            total[s] += e if near else 0.0
    out = np.empty(n_symbols)
    for s in range(n_symbols):
        reached = top[s] > -np.inf
        out[s] = top[s] + _log_pos(total[s]) if reached else -np.inf
    return out


@njit(cache=True, nogil=True)
def bound_step(  # pragma: no cover (compiled)
    state_start: NDArray[np.int64],
    entry_next: NDArray[np.int64],
    entry_base: NDArray[np.float64],
    state_log_backoff: NDArray[np.float64],
    state_parent: NDArray[np.int64],
    after: NDArray[np.float64],
    floor_term: float,
    out: NDArray[np.float64],
) -> None:
    """The k-best search's bound recursion over the back-off graph (search._bound_step)."""
    # out[s] = max(floor, max_e base[e] + after[next[e]], backoff[s] + out[parent[s]]); a
    # parent's index is below its children's, so it is final when they read it.
    # max() compiles to a select, not a hard-to-predict branch (1.5x faster here).
    for s in range(len(out)):
        best = floor_term
        for e in range(state_start[s], state_start[s + 1]):
            best = max(best, entry_base[e] + after[entry_next[e]])
        parent = state_parent[s]
        if parent >= 0:
            best = max(best, state_log_backoff[s] + out[parent])
        out[s] = best
