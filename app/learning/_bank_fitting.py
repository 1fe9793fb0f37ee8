"""How an `HMMBank` runs its per-symbol fits: with joblib locally or in batches on a Dask
cluster, one seed per symbol fixed by the bank's ``random_state`` alone, and the check of a
warm start's shapes. The Baum-Welch itself is `app.learning._hmm_fit` (hmmlearn).
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from app.learning._hmm_start import _SymbolFit


def run_fits(
    jobs: Iterator[Any],
    n_symbols: int,
    *,
    n_jobs: int,
    scheduler_address: str | None,
    progress: bool,
) -> Iterator[tuple[int, _SymbolFit]]:
    """Run the per-symbol fits (``joblib.delayed`` calls) with joblib, or on the Dask cluster
    at ``scheduler_address``, in any order; a tqdm bar when ``progress``."""
    import joblib  # type: ignore[import-untyped]
    from tqdm.auto import tqdm

    bar = tqdm(total=n_symbols, disable=not progress, desc="fit HMMs", unit="symbol")
    with bar:
        if scheduler_address is not None:
            results = _run_on_dask(scheduler_address, list(jobs))
        else:
            parallel = joblib.Parallel(n_jobs=n_jobs, return_as="generator_unordered")
            results = parallel(jobs)
        for k, fit in results:
            bar.update()
            yield k, fit


# Dask tasks per worker thread: enough to even out fits of unequal cost, few enough that the
# scheduler's ~1 ms per task stays small next to fits of 10-100 ms (per-segment symbols).
_TASKS_PER_THREAD = 4


def _run_on_dask(address: str, jobs: list[Any]) -> Iterator[tuple[int, _SymbolFit]]:
    """The fits on the Dask cluster at ``address``, in batches, as they finish.

    One task per symbol (joblib's dask backend) cost more in scheduling than the small fits of
    per-segment symbols; batches of symbols, about ``_TASKS_PER_THREAD`` per worker thread, keep
    every worker busy with one round trip per batch.
    """
    from distributed import Client, as_completed  # heavy import, only when a cluster is used

    from app.learning._hmm_fit import fit_batch

    with Client(address) as client:  # type: ignore[no-untyped-call]
        workers = client.scheduler_info()["workers"].values()
        threads = max(1, sum(int(w.get("nthreads", 1)) for w in workers))
        n_batches = min(len(jobs), _TASKS_PER_THREAD * threads)
        batches = [jobs[i::n_batches] for i in range(n_batches)]  # interleaved: mixed sizes
        futures = [client.submit(fit_batch, batch, pure=False) for batch in batches]
        for future in as_completed(futures):  # type: ignore[no-untyped-call]
            yield from future.result()


def symbol_seeds(random_state: int | np.random.Generator | None, n_symbols: int) -> list[int]:
    """One independent seed per symbol, fixed by random_state alone."""
    entropy: int | None = (
        int(random_state.integers(2**63))
        if isinstance(random_state, np.random.Generator)
        else random_state
    )
    children = np.random.SeedSequence(entropy).spawn(n_symbols)
    return [int(c.generate_state(1)[0]) for c in children]


def start_arrays(
    start: Mapping[str, ArrayLike] | None, n: int, n_features: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """A warm start as (startprob, transmat, means, covars) for ``n`` states, or None when
    there is none or its shapes are not those of a symbol of ``n`` states."""
    if start is None:
        return None
    arrays = tuple(
        np.asarray(start[name], dtype=np.float64)
        for name in ("startprob", "transmat", "means", "covars")
    )
    shapes = ((n,), (n, n), (n, n_features), (n, n_features))
    if tuple(a.shape for a in arrays) != shapes or not all(np.isfinite(a).all() for a in arrays):
        return None
    return arrays[0], arrays[1], arrays[2], arrays[3]
