"""A fitted `Describer` as plain arrays and a JSON manifest, and back (the model file's
content; no pickles: app/training/model_file.py)."""

from __future__ import annotations

import dataclasses
from collections import Counter
from typing import Any

import numpy as np

from app.learning._describer_fit import FittedModules
from app.learning.describer_config import DescriberConfig
from app.learning.hmm_bank import HMMBank
from app.learning.latent import MotionLanguageModel
from app.learning.meanings import MeaningCalibration, Phrase
from app.learning.neighbours import WithinSymbolNeighbours
from app.learning.ngram import NGramModel
from app.learning.normalise import DiscriminantProjection, PoseNormaliser
from app.learning.phrasing import DEFAULT_SUBJECT_SEEDS
from app.learning.recognition import DescriptorModel, RocketExpert
from app.learning.text import Vocabulary


def modules_to_arrays(
    config: DescriberConfig, fps: float, fitted: FittedModules, *, prefilter: bool
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Plain arrays and a JSON-able manifest of a fitted describer (`modules_from_arrays`).

    ``prefilter``: store the bank's prefilter weights (a prefiltered bank: processes that
    memory-map the file then share them, see app/training/model_file.py).
    """
    arrays: dict[str, np.ndarray] = {}
    parts: list[tuple[str, dict[str, np.ndarray]]] = [
        ("normaliser", fitted.normaliser.to_arrays()),
        ("bank", fitted.bank.to_arrays(prefilter=prefilter)),
        ("language", fitted.language.to_arrays()),
        ("ngram", fitted.ngram.to_arrays()),
    ]
    if fitted.descriptor_model is not None:
        parts.append(("descriptor", fitted.descriptor_model.to_arrays()))
    if fitted.rocket is not None:
        parts.append(("rocket", fitted.rocket.to_arrays()))
    for prefix, part in parts:
        arrays.update({f"{prefix}.{name}": value for name, value in part.items()})
    flat_ids: list[int] = []
    lengths: list[int] = []
    owners: list[int] = []
    counts: list[int] = []
    for symbol, table in enumerate(fitted.symbol_sentences):
        for ids, count in table.items():
            flat_ids.extend(ids)
            lengths.append(len(ids))
            owners.append(symbol)
            counts.append(count)
    arrays["sentences.ids"] = np.array(flat_ids, dtype=np.int64)
    arrays["sentences.lengths"] = np.array(lengths, dtype=np.int64)
    arrays["sentences.symbol"] = np.array(owners, dtype=np.int64)
    arrays["sentences.count"] = np.array(counts, dtype=np.int64)
    arrays.update(_phrase_arrays("phrases", fitted.phrases or []))
    if fitted.neighbours is not None and fitted.segment_phrases is not None:
        arrays.update({f"neighbours.{k}": v for k, v in fitted.neighbours.to_arrays().items()})
        arrays.update(_phrase_arrays("segment_phrases", fitted.segment_phrases))
    if fitted.calibration is not None:
        arrays.update({f"calibration.{k}": v for k, v in fitted.calibration.to_arrays().items()})
    if fitted.held_out_uncertainty is not None:
        arrays["segments.held_out_uncertainty"] = fitted.held_out_uncertainty
    seg_owner = [s for s, members in enumerate(fitted.symbol_segments) for _ in members]
    arrays["segments.symbol"] = np.array(seg_owner, dtype=np.int64)
    arrays["segments.index"] = np.array(
        [m for members in fitted.symbol_segments for m in members], dtype=np.int64
    )
    plain_config = dataclasses.asdict(config)
    plain_config["subject_seeds"] = list(config.subject_seeds)
    meta = {
        "config": plain_config,
        "vocabulary": list(fitted.vocabulary.words),
        "n_symbols": len(fitted.symbol_sentences),
        "fps": fps,
        "temperature": fitted.temperature,
        "subjects": sorted(" ".join(s) for s in fitted.subjects),
    }
    return arrays, meta


def modules_from_arrays(
    arrays: dict[str, np.ndarray], meta: dict[str, Any]
) -> tuple[DescriberConfig, float, FittedModules]:
    """The configuration, frame rate and fitted modules saved by `modules_to_arrays`."""
    raw_config = dict(meta["config"])
    raw_config["subject_seeds"] = tuple(raw_config.get("subject_seeds", DEFAULT_SUBJECT_SEEDS))
    config = DescriberConfig(**raw_config)

    def part(prefix: str) -> dict[str, np.ndarray]:
        return {k[len(prefix) + 1 :]: v for k, v in arrays.items() if k.startswith(prefix + ".")}

    normaliser: PoseNormaliser | DiscriminantProjection
    if config.front_end == "discriminant":
        normaliser = DiscriminantProjection.from_arrays(part("normaliser"))
    else:
        normaliser = PoseNormaliser.from_arrays(
            part("normaliser"),
            remove_sequence_mean=config.remove_sequence_mean,
            n_components=config.pca_components,
        )
    bank = HMMBank.from_arrays(part("bank"))
    language = MotionLanguageModel.from_arrays(part("language"))
    ngram = NGramModel.from_arrays(part("ngram"))
    descriptor_arrays = part("descriptor")
    descriptor_model = DescriptorModel.from_arrays(descriptor_arrays) if descriptor_arrays else None
    rocket_arrays = part("rocket")
    rocket = RocketExpert.from_arrays(rocket_arrays) if rocket_arrays else None
    vocabulary = Vocabulary(tuple(meta["vocabulary"]))
    n_symbols = int(meta["n_symbols"])

    symbol_sentences: list[Counter[tuple[int, ...]]] = [Counter() for _ in range(n_symbols)]
    for ids, symbol, count in zip(
        _runs(arrays["sentences.ids"], arrays["sentences.lengths"]),
        arrays["sentences.symbol"],
        arrays["sentences.count"],
        strict=True,
    ):
        symbol_sentences[int(symbol)][ids] = int(count)
    phrases = _phrases_from_arrays(arrays, "phrases", n_symbols)
    neighbour_arrays = part("neighbours")
    neighbours = segment_phrases = None
    if neighbour_arrays:
        neighbours = WithinSymbolNeighbours.from_arrays(neighbour_arrays)
        segment_phrases = _phrases_from_arrays(arrays, "segment_phrases", len(neighbours.symbols))
    calibration_arrays = part("calibration")
    symbol_segments: list[list[int]] = [[] for _ in range(n_symbols)]
    for symbol, index in zip(arrays["segments.symbol"], arrays["segments.index"], strict=True):
        symbol_segments[int(symbol)].append(int(index))
    return (
        config,
        float(meta["fps"]),
        FittedModules(
            normaliser,
            bank,
            language,
            ngram,
            vocabulary,
            symbol_sentences,
            symbol_segments,
            descriptor_model=descriptor_model,
            rocket=rocket,
            temperature=float(meta["temperature"]),
            phrases=phrases,
            subjects=frozenset(tuple(s.split()) for s in meta["subjects"]),
            calibration=(
                MeaningCalibration.from_arrays(calibration_arrays) if calibration_arrays else None
            ),
            neighbours=neighbours,
            segment_phrases=segment_phrases,
            held_out_uncertainty=arrays.get("segments.held_out_uncertainty"),
        ),
    )


def _runs(ids: np.ndarray, lengths: np.ndarray) -> list[tuple[int, ...]]:
    """Variable-length id runs stored flat. Plain ints sliced from one list: a model of 15,000
    symbols holds ~400,000 ids."""
    flat, ends = ids.tolist(), np.cumsum(lengths).tolist()
    return [tuple(flat[e - n : e]) for e, n in zip(ends, lengths.tolist(), strict=True)]


def _phrase_arrays(prefix: str, tables: list[list[Phrase]]) -> dict[str, np.ndarray]:
    """Per-row phrase tables (rows: symbols, or segments) as flat arrays under ``prefix``."""
    rest_ids: list[int] = []
    subject_ids: list[int] = []
    rest_lengths: list[int] = []
    subject_lengths: list[int] = []
    owner: list[int] = []
    weight: list[float] = []
    support: list[float] = []
    subject_share: list[float] = []
    for row, phrases in enumerate(tables):
        for phrase in phrases:
            rest_ids.extend(phrase.rest)
            rest_lengths.append(len(phrase.rest))
            subject_ids.extend(phrase.subject)
            subject_lengths.append(len(phrase.subject))
            owner.append(row)
            weight.append(phrase.weight)
            support.append(phrase.support)
            subject_share.append(phrase.subject_share)
    return {
        f"{prefix}.rest_ids": np.array(rest_ids, dtype=np.int64),
        f"{prefix}.rest_lengths": np.array(rest_lengths, dtype=np.int64),
        f"{prefix}.subject_ids": np.array(subject_ids, dtype=np.int64),
        f"{prefix}.subject_lengths": np.array(subject_lengths, dtype=np.int64),
        f"{prefix}.symbol": np.array(owner, dtype=np.int64),
        f"{prefix}.weight": np.array(weight, dtype=np.float64),
        f"{prefix}.support": np.array(support, dtype=np.float64),
        f"{prefix}.subject_share": np.array(subject_share, dtype=np.float64),
    }


def _phrases_from_arrays(
    arrays: dict[str, np.ndarray], prefix: str, n_rows: int
) -> list[list[Phrase]]:
    """What `_phrase_arrays` stored under ``prefix``, as ``n_rows`` tables."""
    tables: list[list[Phrase]] = [[] for _ in range(n_rows)]
    # Models saved before supports were kept: every meaning counts as fully supported.
    supports = arrays.get(f"{prefix}.support", np.ones(len(arrays[f"{prefix}.weight"])))
    # ... and before subject shares were: every phrase's subject counts as its only one.
    shares = arrays.get(f"{prefix}.subject_share", np.ones(len(arrays[f"{prefix}.weight"])))
    for rest, subject, row, weight, support, share in zip(
        _runs(arrays[f"{prefix}.rest_ids"], arrays[f"{prefix}.rest_lengths"]),
        _runs(arrays[f"{prefix}.subject_ids"], arrays[f"{prefix}.subject_lengths"]),
        arrays[f"{prefix}.symbol"],
        arrays[f"{prefix}.weight"],
        supports,
        shares,
        strict=True,
    ):
        tables[int(row)].append(Phrase(rest, subject, float(weight), float(support), float(share)))
    return tables
