"""Fitted HMMs kept between training runs, by fit key: what makes a retrain incremental.

Every HMM a training run fits (the bank's, and those of the held-out folds that the evaluation
and the calibration refit) is stored here under its fit key: a SHA-256 of the exact inputs of
the fit (`HMMBank._fit_key`). The next run passes the cache to `HMMBank.fit` as ``reuse``, so
a symbol whose segments and features did not change is not refit, in any of those fits; its
result is the same as a refit (Baum-Welch from a deterministic start). After a successful run
the entries it did not use are removed, so the cache holds about one run's fits.

One small ``.npz`` per key (``allow_pickle=False``), written to a temporary file and renamed:
a crash or a concurrent writer leaves either no entry or a whole one. An unreadable entry is
deleted and counts as absent (the symbol is refit).
"""

from __future__ import annotations

import logging
import os
import re
import tempfile
import zipfile
from collections.abc import Iterator, Mapping, MutableMapping
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)

FIELDS = ("startprob", "transmat", "means", "covars")
_KEY = re.compile(r"[0-9a-f]{64}")


class FitCache(MutableMapping[str, Mapping[str, np.ndarray]]):
    """Fitted HMM parameters by fit key, one file each in ``directory``.

    ``fallback`` (e.g. the active model's fits, `trained_model.bank_reuse_from`) is read when the
    directory lacks a key; what is found there is written to the directory too.
    """

    def __init__(
        self, directory: Path, fallback: Mapping[str, Mapping[str, np.ndarray]] | None = None
    ) -> None:
        self.directory = directory
        self.fallback = fallback or {}
        self.used: set[str] = set()  # read or written by this run
        self.hits = 0
        self.stored = 0
        self.failed_writes = 0

    def _path(self, key: str) -> Path:
        if not _KEY.fullmatch(key):
            raise KeyError(key)
        return self.directory / f"{key}.npz"

    def __contains__(self, key: object) -> bool:
        if not isinstance(key, str) or not _KEY.fullmatch(key):
            return False
        return self._path(key).is_file() or key in self.fallback

    def __getitem__(self, key: str) -> Mapping[str, np.ndarray]:
        path = self._path(key)
        try:
            with np.load(path, allow_pickle=False) as stored:
                value = {name: stored[name] for name in FIELDS}
        except FileNotFoundError:
            if key not in self.fallback:
                raise KeyError(key) from None
            value = {name: np.asarray(self.fallback[key][name]) for name in FIELDS}
            self[key] = value
        except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError) as e:
            log.warning("fit cache entry %s is unreadable (%s); it will be refit", path.name, e)
            path.unlink(missing_ok=True)
            raise KeyError(key) from None
        self.used.add(key)
        self.hits += 1
        return value

    def __setitem__(self, key: str, value: Mapping[str, np.ndarray]) -> None:
        """Store an entry; a cache that cannot write (full disk, no folder) only costs reuse."""
        path = self._path(key)
        tmp: str | None = None
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.directory, prefix=".fit-", suffix=".tmp")
            with os.fdopen(fd, "wb") as out:
                np.savez(
                    out,
                    startprob=np.asarray(value["startprob"]),
                    transmat=np.asarray(value["transmat"]),
                    means=np.asarray(value["means"]),
                    covars=np.asarray(value["covars"]),
                )
            os.replace(tmp, path)
        except OSError as e:
            if tmp is not None:
                Path(tmp).unlink(missing_ok=True)
            if not self.failed_writes:
                log.warning("fit cache %s cannot be written (%s): fits are not kept", path, e)
            self.failed_writes += 1
            return
        except BaseException:
            if tmp is not None:
                Path(tmp).unlink(missing_ok=True)
            raise
        self.used.add(key)
        self.stored += 1

    def __delitem__(self, key: str) -> None:
        path = self._path(key)
        if not path.is_file():
            raise KeyError(key)
        path.unlink()

    def __iter__(self) -> Iterator[str]:
        if not self.directory.is_dir():
            return iter(())
        return iter(p.stem for p in self.directory.glob("*.npz") if _KEY.fullmatch(p.stem))

    def __len__(self) -> int:
        return sum(1 for _ in self)

    def prune(self) -> int:
        """Remove the entries this run did not use (and stray temporary files); their count."""
        removed = 0
        if self.failed_writes:  # what this run fitted is not all here: keep what there is
            return removed
        for key in list(self):
            if key not in self.used:
                self._path(key).unlink(missing_ok=True)
                removed += 1
        if self.directory.is_dir():
            for stray in self.directory.glob(".fit-*.tmp"):
                stray.unlink(missing_ok=True)
        return removed
