"""How a `Describer` is fitted: symbols from the crowd's words and the motion, the front end,
the HMM bank and the other experts, the probability calibration on held-out folds, and the
language modules. `fit_modules` returns what was learnt (`FittedModules`); `Describer.fit` is
the entry point.
"""

from __future__ import annotations

import dataclasses
import logging
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.learning._recognise import model_input, recognition_scores
from app.learning.describer_config import DescriberConfig, check_config
from app.learning.evaluation import LabelIndex
from app.learning.grouping import group_segments, split_by_words_and_motion
from app.learning.hmm_bank import HMMBank
from app.learning.latent import MotionLanguageModel
from app.learning.meanings import (
    MeaningCalibration,
    MeaningTable,
    Phrase,
    ShownMeaning,
    phrase_tables,
)
from app.learning.neighbours import (
    ANYWHERE_SHARES,
    WithinSymbolNeighbours,
    blend,
    lead_rows,
)
from app.learning.neighbours import fit_temperature as fit_neighbour_temperature
from app.learning.ngram import NGramModel
from app.learning.normalise import DiscriminantProjection, PoseNormaliser
from app.learning.phrasing import (
    FUNCTION_WORDS,
    learn_subject_phrases,
    meaning_key,
    split_subject,
    stem,
    stems,
)
from app.learning.recognition import DescriptorModel, RocketExpert, fit_temperature, softmax
from app.learning.text import Vocabulary, tokenize
from app.motion.descriptors import (
    DESCRIPTOR_NAMES,
    DESCRIPTOR_RESOLUTION,
    segment_descriptor,
    with_trajectory,
)

log = logging.getLogger(__name__)


@dataclass
class FittedModules:
    """Everything `fit_modules` learns: what a fitted `Describer` holds besides its
    hyperparameters (see its attributes)."""

    normaliser: PoseNormaliser | DiscriminantProjection
    bank: HMMBank
    language: MotionLanguageModel
    ngram: NGramModel
    vocabulary: Vocabulary
    symbol_sentences: list[Counter[tuple[int, ...]]]
    symbol_segments: list[list[int]]
    descriptor_model: DescriptorModel | None = None
    rocket: RocketExpert | None = None
    temperature: float = 1.0
    phrases: list[list[Phrase]] | None = None
    subjects: frozenset[tuple[str, ...]] = frozenset()
    calibration: MeaningCalibration | None = None
    neighbours: WithinSymbolNeighbours | None = None
    segment_phrases: list[list[Phrase]] | None = None  # per training segment, with neighbours
    # Per training segment, 1 - the calibrated probability of the top sentence its calibration
    # fold gave it (a model that never saw it); NaN where no fold could describe it.
    held_out_uncertainty: np.ndarray | None = None


@dataclass(frozen=True)
class WarmStart:
    """An earlier fitted describer to warm-start the HMMs of a new fit from.

    ``symbol_of_segment[i]`` is the earlier model's symbol of the new fit's segment ``i`` (None
    for a segment it did not train on). A new symbol whose segments changed starts Baum-Welch
    from the earlier symbol that held most of them: its states' alignment of those segments
    (Viterbi, in the earlier front end) gives the start's means and variances in the new front
    end, and its transitions are kept; it then runs ``config.warm_iter`` iterations instead of
    ``config.n_iter``. The earlier model's features must be laid out as the new fit's.
    """

    normaliser: PoseNormaliser | DiscriminantProjection
    bank: HMMBank
    config: DescriberConfig
    fps: float
    symbol_of_segment: Sequence[int | None]

    def subset(self, indices: Sequence[int]) -> WarmStart:
        """The same start for a fit on the segments ``indices`` of this one's."""
        return dataclasses.replace(
            self, symbol_of_segment=[self.symbol_of_segment[int(i)] for i in indices]
        )


@dataclass(frozen=True)
class _History:
    """What earlier fits offer this one: HMMs by fit key (``bank_reuse``), and per segment
    (by index into the whole fit) its earlier symbol and that symbol's Viterbi state path."""

    bank_reuse: Mapping[str, Mapping[str, np.ndarray]] | None = None
    previous: HMMBank | None = None
    alignment: Mapping[int, tuple[int, np.ndarray]] = dataclasses.field(default_factory=dict)


def _alignment(
    warm: WarmStart | None, segment_features: Sequence[np.ndarray]
) -> dict[int, tuple[int, np.ndarray]]:
    """Per segment the earlier model knew: (its earlier symbol, that symbol's state path)."""
    if warm is None:
        return {}
    if len(warm.symbol_of_segment) != len(segment_features):
        raise ValueError(
            f"warm start names symbols of {len(warm.symbol_of_segment)} segments for "
            f"{len(segment_features)}"
        )
    models: dict[int, Any] = {}
    out: dict[int, tuple[int, np.ndarray]] = {}
    for i, old in enumerate(warm.symbol_of_segment):
        if old is None or not 0 <= old < warm.bank.n_symbols_:
            continue
        z = model_input(segment_features[i], warm.normaliser, warm.config, warm.fps)
        if z.shape[1] != warm.bank.n_features_:
            raise ValueError("the warm start's model reads other features than this fit")
        if old not in models:
            models[old] = warm.bank.to_hmmlearn(old)
        _, path = models[old].decode(z)
        out[i] = (int(old), np.asarray(path, dtype=np.int64))
    return out


def _warm_starts(
    history: _History,
    segment_index: np.ndarray,
    projected: Sequence[np.ndarray],
    symbols: np.ndarray,
    config: DescriberConfig,
) -> list[dict[str, np.ndarray] | None] | None:
    """Per symbol of a fit, its start from the earlier model (see `WarmStart`), or None."""
    if history.previous is None or not history.alignment:
        return None
    previous = history.previous
    starts: list[dict[str, np.ndarray] | None] = []
    for k in range(int(symbols.max()) + 1):
        rows = np.flatnonzero(symbols == k)
        known = [
            (r, history.alignment[int(segment_index[r])])
            for r in rows.tolist()
            if int(segment_index[r]) in history.alignment
        ]
        if not known:
            starts.append(None)
            continue
        old = Counter(o for _, (o, _) in known).most_common(1)[0][0]
        n = min(config.n_states, max(2, min(len(projected[r]) for r in rows.tolist())))
        if int(previous.n_states_[old]) != n:
            starts.append(None)
            continue
        frames = np.concatenate([projected[r] for r, (o, _) in known if o == old])
        states = np.concatenate([path for _, (o, path) in known if o == old])
        counts = np.bincount(states, minlength=n)
        if len(counts) != n or np.any(counts < 2):
            starts.append(None)  # a state the aligned frames never reach: start cold
            continue
        means = np.stack([frames[states == j].mean(axis=0) for j in range(n)])
        covars = np.stack([frames[states == j].var(axis=0) for j in range(n)])
        starts.append(
            {
                "startprob": previous.startprob_[old, :n].copy(),
                "transmat": previous.transmat_[old, :n, :n].copy(),
                "means": means,
                "covars": np.maximum(covars, config.min_covar),
            }
        )
    return starts


def _symbols(
    tokens: list[list[list[str]]],
    rests: list[list[tuple[str, ...]]],
    descriptors: np.ndarray,
    config: DescriberConfig,
) -> np.ndarray:
    if config.grouping == "words-motion":
        words = [[stems(rest) for rest in segment] for segment in rests]
        symbols, splits = split_by_words_and_motion(
            words,
            descriptors,
            alpha=config.split_alpha,
            word_share=config.split_word_share,
            min_side=config.split_min_side,
            prior_df=config.split_prior_df,
            resolution=np.array(DESCRIPTOR_RESOLUTION),
            function_words=frozenset(stem(w) for w in FUNCTION_WORDS),
        )
        for split in splits:
            log.info(
                "split %d segments by %r (%d say it) and %s (p = %.2g)",
                split.n_segments,
                split.word,
                split.n_with,
                DESCRIPTOR_NAMES[split.descriptor],
                split.p_value,
            )
        return symbols
    return group_segments(
        tokens, method=config.grouping, distance_threshold=config.grouping_threshold
    )


def _fit_recognisers(
    sequences: Sequence[np.ndarray],
    descriptors: np.ndarray,
    symbols: np.ndarray,
    config: DescriberConfig,
    fps: float,
    *,
    random_state: int,
    n_jobs: int,
    scheduler_address: str | None,
    progress: bool,
    history: _History,
    segment_index: np.ndarray,
    on_symbol: Callable[[int, int], None] | None,
) -> tuple[PoseNormaliser | DiscriminantProjection, HMMBank, DescriptorModel, RocketExpert | None]:
    """The front end, the HMM bank, the descriptor model and (when configured) the MiniRocket
    expert for fixed symbols; ``segment_index[i]`` is sequence i's index in the whole fit."""
    inputs = [with_trajectory(s, fps) for s in sequences] if config.trajectory else list(sequences)
    normaliser: PoseNormaliser | DiscriminantProjection
    if config.front_end == "discriminant":
        n_symbols = int(symbols.max()) + 1
        # At least 8 directions even for few symbols (LDA gives n_symbols - 1 informative ones).
        n_out = int(np.clip(n_symbols - 1, 8, config.pca_components or 24))
        normaliser = DiscriminantProjection(n_out, config.discriminant_shrinkage)
        normaliser.fit(inputs, symbols)
    else:
        normaliser = PoseNormaliser(config.remove_sequence_mean, config.pca_components)
        normaliser.fit(inputs)
    projected = [normaliser.transform(f) for f in inputs]
    bank = HMMBank(
        config.n_states,
        n_iter=config.n_iter,
        warm_iter=config.warm_iter,
        min_covar=config.min_covar,
        topology=config.topology,
        n_jobs=n_jobs,
        scheduler_address=scheduler_address,
        random_state=random_state,
        progress=progress,
    ).fit(
        np.concatenate(projected),
        np.array([len(s) for s in projected]),
        symbols,
        reuse=history.bank_reuse,
        on_symbol=on_symbol,
        warm_start=_warm_starts(history, segment_index, projected, symbols, config),
    )
    rocket = None
    if config.rocket_expert and config.recognition == "fused":
        rocket = RocketExpert(random_state=random_state).fit(sequences, symbols)
    return normaliser, bank, DescriptorModel().fit(descriptors, symbols), rocket


@dataclass(frozen=True)
class _HeldOutFold:
    """The recognisers refitted without one fold's segments (the same symbols, renumbered)."""

    train: np.ndarray  # segment indices the recognisers saw
    test: np.ndarray  # segment indices held out
    renumber: dict[int, int]  # symbol -> its index among the symbols left in training
    symbols: np.ndarray  # the training segments' renumbered symbols
    normaliser: PoseNormaliser | DiscriminantProjection
    bank: HMMBank
    descriptor_model: DescriptorModel
    rocket: RocketExpert | None

    def scores(
        self, features: np.ndarray, descriptor: np.ndarray, config: DescriberConfig, fps: float
    ) -> np.ndarray:
        """Recognition scores of a held-out segment (its features and segment descriptor)
        under this fold's recognisers."""
        log_likelihoods = self.bank.score(model_input(features, self.normaliser, config, fps))
        return recognition_scores(
            log_likelihoods,
            features,
            self.descriptor_model,
            config,
            fps,
            self.rocket,
            descriptor=descriptor,
        )


@dataclass(frozen=True)
class _FoldInputs:
    """What every held-out fold refits the recognisers from: the segments, their descriptors
    and symbols, the configuration, and how the HMMs are fitted."""

    segment_features: Sequence[np.ndarray]
    descriptors: np.ndarray
    symbols: np.ndarray
    config: DescriberConfig
    fps: float
    random_state: int
    n_jobs: int
    scheduler_address: str | None
    history: _History


def _held_out_folds(inputs: _FoldInputs, folds: np.ndarray) -> Iterator[_HeldOutFold]:
    """Per fold (``folds``: each segment's), the recognisers fitted on the other folds; a fold
    with nothing to score is skipped."""
    symbols = inputs.symbols
    for fold in range(int(folds.max()) + 1):
        train = np.flatnonzero(folds != fold)
        test = np.flatnonzero(folds == fold)
        present = np.unique(symbols[train])
        # No fit when nothing held out could be scored: a fold needs two symbols left, and a
        # held-out segment whose symbol is among them (never so with a symbol per segment).
        if len(present) < 2 or not np.isin(symbols[test], present).any():
            continue
        renumber = {int(s): i for i, s in enumerate(present)}
        train_symbols = np.array([renumber[int(s)] for s in symbols[train]])
        normaliser, bank, descriptor_model, rocket = _fit_recognisers(
            [inputs.segment_features[int(i)] for i in train],
            inputs.descriptors[train],
            train_symbols,
            inputs.config,
            inputs.fps,
            random_state=inputs.random_state,
            n_jobs=inputs.n_jobs,
            scheduler_address=inputs.scheduler_address,
            progress=False,
            history=inputs.history,
            segment_index=train,
            on_symbol=None,
        )
        yield _HeldOutFold(
            train, test, renumber, train_symbols, normaliser, bank, descriptor_model, rocket
        )


def _calibrated_temperature(inputs: _FoldInputs, groups: Sequence[str]) -> float:
    """T for softmax(T * recognition scores), fitted on clip-grouped held-out folds.

    Each fold refits the recognisers on the other clips (same symbols) and scores its own
    segments; T maximises the held-out log-likelihood of their symbols. 1.0 when there are too
    few clips to hold any out.
    """
    config, fps, symbols = inputs.config, inputs.fps, inputs.symbols
    folds = _grouped_folds(groups, config.calibration_folds, inputs.random_state)
    if folds is None:
        return 1.0
    held_scores: list[np.ndarray] = []
    truth: list[int] = []
    for fold in _held_out_folds(inputs, folds):
        for i in fold.test.tolist():
            if int(symbols[i]) not in fold.renumber:
                continue  # its symbol has no training segment in this fold
            held_scores.append(
                fold.scores(inputs.segment_features[i], inputs.descriptors[i], config, fps)
            )
            truth.append(fold.renumber[int(symbols[i])])
    if not truth:
        return 1.0
    upper = 10.0 if config.recognition == "fused" else 100.0
    temperature = fit_temperature(held_scores, truth, bounds=(1e-3, upper))
    log.info("probability temperature %.3g from %d held-out segments", temperature, len(truth))
    return temperature


def fit_modules(
    segment_features: Sequence[np.ndarray],
    segment_sentences: Sequence[Sequence[str]],
    config: DescriberConfig,
    *,
    fps: float = 15.0,
    groups: Sequence[str] | None = None,
    random_state: int = 0,
    n_jobs: int = 1,
    scheduler_address: str | None = None,
    progress: bool = False,
    bank_reuse: Mapping[str, Mapping[str, np.ndarray]] | None = None,
    warm_start: WarmStart | None = None,
    on_progress: Callable[[str, float], None] | None = None,
) -> FittedModules:
    """Train every module from segments and the sentences written for them (`Describer.fit`).

    Parameters
    ----------
    segment_features : per segment, features of shape (n_frames_i, n_features) at ``fps``
    segment_sentences : per segment, its sentences as typed
    fps : the features' frame rate
    groups : per segment, its clip (held-out calibration folds keep a clip's segments together);
        None treats every segment as its own clip
    bank_reuse : earlier HMM fits by fit key, passed to `HMMBank.fit` as ``reuse`` for the
        bank and for the calibration folds' banks (a mutable mapping is a fit cache: every HMM
        fitted here is added to it, so that the next training reuses the folds' fits too)
    warm_start : an earlier model to start the HMMs of changed symbols from (`WarmStart`)
    on_progress : called with (stage, fraction done): ``"fit HMMs"`` after each symbol,
        ``"language"`` at the start (0) and end (1) of the language modules
    """
    check_config(config)
    if len(segment_features) != len(segment_sentences):
        raise ValueError(
            f"{len(segment_features)} segments but {len(segment_sentences)} sentence lists"
        )
    if not segment_features:
        raise ValueError("no segments to train on")
    if groups is not None and len(groups) != len(segment_features):
        raise ValueError(f"{len(segment_features)} segments but {len(groups)} groups")
    tokens = [[tokenize(s) for s in sentences] for sentences in segment_sentences]
    tokens = [[t for t in sentences if t] for sentences in tokens]
    if any(not sentences for sentences in tokens):
        empty = [i for i, sentences in enumerate(tokens) if not sentences]
        raise ValueError(f"segments {empty[:10]} have no sentence with a word in it")

    subjects = learn_subject_phrases(
        (t for sentences in tokens for t in sentences), config.subject_seeds
    )
    split = [[split_subject(t, subjects) for t in sentences] for sentences in tokens]
    rests = [[rest for _, rest in segment] for segment in split]
    descriptors = np.array([segment_descriptor(f, fps) for f in segment_features])
    symbols = _symbols(tokens, rests, descriptors, config)
    n_symbols = int(symbols.max()) + 1
    log.info("%d segments grouped into %d motion symbols", len(tokens), n_symbols)

    def symbol_done(n_done: int, n_symbols: int) -> None:
        if on_progress is not None:
            on_progress("fit HMMs", n_done / n_symbols)

    history = _History(
        bank_reuse,
        warm_start.bank if warm_start is not None else None,
        _alignment(warm_start, segment_features),
    )

    normaliser, bank, descriptor_model, rocket = _fit_recognisers(
        segment_features,
        descriptors,
        symbols,
        config,
        fps,
        random_state=random_state,
        n_jobs=n_jobs,
        scheduler_address=scheduler_address,
        progress=progress,
        history=history,
        segment_index=np.arange(len(segment_features)),
        on_symbol=symbol_done,
    )
    fold_inputs = _FoldInputs(
        segment_features,
        descriptors,
        symbols,
        config,
        fps,
        random_state,
        n_jobs,
        scheduler_address,
        history,
    )
    fold_groups = list(groups) if groups is not None else [str(i) for i in range(len(tokens))]
    temperature = 1.0
    if config.sentences == "consensus" and config.calibration_folds:
        temperature = _calibrated_temperature(fold_inputs, fold_groups)
    if on_progress is not None:
        on_progress("language", 0.0)

    vocabulary = Vocabulary.build(s for sentences in tokens for s in sentences)
    encoded = [
        [tuple(int(i) for i in vocabulary.encode(s)) for s in sentences] for sentences in tokens
    ]
    counts = np.zeros((n_symbols, len(vocabulary)))
    symbol_sentences: list[Counter[tuple[int, ...]]] = [Counter() for _ in range(n_symbols)]
    symbol_segments: list[list[int]] = [[] for _ in range(n_symbols)]
    for segment, (symbol, sentences) in enumerate(zip(symbols.tolist(), encoded, strict=True)):
        symbol_segments[symbol].append(segment)
        for ids in sentences:
            symbol_sentences[symbol][ids] += 1
            np.add.at(counts[symbol], list(ids), 1.0)
    said = [
        [
            (
                tuple(int(i) for i in vocabulary.encode(subject)),
                tuple(int(i) for i in vocabulary.encode(rest)),
            )
            for subject, rest in segment
        ]
        for segment in split
    ]

    def meaning_of(rest: tuple[int, ...]) -> tuple[str, ...]:
        return meaning_key(vocabulary.decode(rest))

    phrases = phrase_tables(said, symbols.tolist(), n_symbols, meaning_of)
    neighbours = segment_phrases = None
    neighbour_temperature = float("inf")
    if _uses_neighbours(config) and descriptor_model is not None:
        neighbour_temperature = fit_neighbour_temperature(
            descriptors,
            symbols,
            fold_groups,
            [_meaning_shares(segment, meaning_of) for segment in said],
            descriptor_model,
        )
        log.info("within-symbol neighbours: temperature %g", neighbour_temperature)
        neighbours = WithinSymbolNeighbours(
            descriptors, symbols, descriptor_model, neighbour_temperature
        )
        segment_phrases = phrase_tables(said, list(range(len(said))), len(said), meaning_of)
    calibration: MeaningCalibration | None = None
    held_out_uncertainty: np.ndarray | None = None
    if config.sentences == "consensus" and config.probability_folds:
        calibration, held_out_uncertainty, anywhere_share = _meaning_calibration(
            fold_inputs,
            said,
            meaning_of,
            fold_groups,
            temperature=temperature,
            neighbour_temperature=neighbour_temperature,
        )
        if neighbours is not None:
            neighbours.anywhere_share = anywhere_share
    language = MotionLanguageModel(
        min(config.n_latent, n_symbols), n_iter=config.latent_iter, random_state=random_state
    ).fit(counts)
    ngram = NGramModel(
        config.ngram_order, smoothing=config.smoothing, end_token=config.end_token
    ).fit([ids for sentences in encoded for ids in sentences], len(vocabulary))
    if on_progress is not None:
        on_progress("language", 1.0)
    return FittedModules(
        normaliser,
        bank,
        language,
        ngram,
        vocabulary,
        symbol_sentences,
        symbol_segments,
        descriptor_model=descriptor_model,
        rocket=rocket,
        temperature=temperature,
        phrases=phrases,
        subjects=subjects,
        calibration=calibration,
        neighbours=neighbours,
        segment_phrases=segment_phrases,
        held_out_uncertainty=held_out_uncertainty,
    )


def _uses_neighbours(config: DescriberConfig) -> bool:
    return (
        config.within_symbol_neighbours
        and config.sentences == "consensus"
        and config.recognition != "hmm"
    )


def _meaning_shares(
    segment: Sequence[tuple[tuple[int, ...], tuple[int, ...]]],
    meaning_of: Callable[[tuple[int, ...]], tuple[str, ...]],
) -> dict[tuple[str, ...], float]:
    """The share of one segment's sentences that say each meaning."""
    shares: dict[tuple[str, ...], float] = {}
    for _, rest in segment:
        key = meaning_of(rest)
        shares[key] = shares.get(key, 0.0) + 1.0 / len(segment)
    return shares


# Shown sentences per held-out segment that the meaning calibration learns from (describe's k).
_CALIBRATION_K = 5
# Below this many training segments a calibration would be fitted to noise (and training a
# handful of clips should stay quick): the evidence is shown as it is.
MIN_CALIBRATION_SEGMENTS = 30


def _grouped_folds(groups: Sequence[str], n_folds: int, random_state: int) -> np.ndarray | None:
    """Fold of each segment, whole groups (clips or sessions) to a fold; None if too few."""
    unique = sorted(set(groups))
    n_folds = min(n_folds, len(unique))
    if n_folds < 2:
        return None
    order = np.random.default_rng(random_state).permutation(len(unique))
    fold_of = {unique[j]: rank % n_folds for rank, j in enumerate(order)}
    return np.array([fold_of[g] for g in groups])


def _meaning_calibration(
    inputs: _FoldInputs,
    said: Sequence[Sequence[tuple[tuple[int, ...], tuple[int, ...]]]],
    meaning_of: Callable[[tuple[int, ...]], tuple[str, ...]],
    groups: Sequence[str],
    *,
    temperature: float,
    neighbour_temperature: float = float("inf"),
) -> tuple[MeaningCalibration | None, np.ndarray | None, float]:
    """The meaning probabilities' calibration, fitted on group-held-out folds of the training set,
    and each training segment's held-out uncertainty (1 - the calibrated probability of the top
    sentence its fold gave it; 1 where the fold found no sentence; NaN where its symbol had no
    segment left in the fold).

    Each fold refits the recognisers and the meaning table on the other groups (same symbols)
    and describes its own segments as ``Describer`` would. A shown meaning counts as right by
    label accuracy's rule with the learner's symbols for labels: the training sentences with
    that meaning come mostly from segments of the held-out segment's symbol. None with fewer
    than ``MIN_CALIBRATION_SEGMENTS`` segments, too few groups to hold any out, or no
    held-out segment with a symbol left to find (and then no uncertainties either).

    With the neighbours and ``config.anywhere_vote``, the folds describe under every share of
    ``ANYWHERE_SHARES`` that the nearest segments' vote may get (`neighbours.blend`); the
    calibration is fitted for the share they support (`_vote_share`), which is returned third
    (0 without a calibration).
    """
    config, fps, symbols = inputs.config, inputs.fps, inputs.symbols
    if len(inputs.segment_features) < MIN_CALIBRATION_SEGMENTS:
        return None, None, 0.0
    folds = _grouped_folds(groups, config.probability_folds, inputs.random_state)
    if folds is None:
        return None, None, 0.0
    # Per share of the posterior the nearest segments' vote may get, what the folds showed.
    shares = ANYWHERE_SHARES if config.anywhere_vote and _uses_neighbours(config) else (0.0,)
    held_out = {share: _HeldOutShown() for share in shares}
    # Per held-out segment, the chance of its own symbol by the recognisers and by the vote.
    truth_chances: list[tuple[float, float]] = []
    for fold in _held_out_folds(inputs, folds):
        renumber, train, test, train_symbols = fold.renumber, fold.train, fold.test, fold.symbols
        table = MeaningTable(
            phrase_tables(
                [said[int(i)] for i in train], train_symbols.tolist(), len(renumber), meaning_of
            ),
            meaning_of,
        )
        neighbours = None
        if _uses_neighbours(config) and fold.descriptor_model is not None:
            # As describe weighs them: the fold's segments, each its own row.
            neighbours = WithinSymbolNeighbours(
                inputs.descriptors[train],
                train_symbols,
                fold.descriptor_model,
                neighbour_temperature,
            )
            table = MeaningTable(
                phrase_tables(
                    [said[int(i)] for i in train], list(range(len(train))), len(train), meaning_of
                ),
                meaning_of,
            )
        labels = LabelIndex(
            [meaning_of(rest) for i in train.tolist() for _, rest in said[i]],
            [str(renumber[int(symbols[i])]) for i in train.tolist() for _ in said[i]],
        )
        for i in test.tolist():
            if int(symbols[i]) not in renumber:
                continue  # its symbol has no training segment in this fold
            scores = fold.scores(inputs.segment_features[i], inputs.descriptors[i], config, fps)
            recognised = softmax(scores, temperature)
            truth = str(renumber[int(symbols[i])])
            own = {meaning_of(rest) for _, rest in said[i]}
            vote = None
            if neighbours is not None and len(shares) > 1:
                # The fold's bank scores every symbol (no prefilter): the vote as it is.
                vote = neighbours.vote(inputs.descriptors[i], len(renumber))
                found = renumber[int(symbols[i])]
                truth_chances.append((float(recognised[found]), float(vote[found])))
            for share, seen in held_out.items():
                posterior = recognised if vote is None else blend(recognised, vote, share)
                weights, n_rows, lead = posterior, config.n_mix_symbols, None
                if neighbours is not None:
                    weights = neighbours.posterior(
                        posterior, inputs.descriptors[i], config.n_mix_symbols
                    )
                    n_rows = int(np.count_nonzero(weights))
                    lead = lead_rows(train_symbols, weights)  # as describe chooses the first
                ranked = table.rank(
                    weights, _CALIBRATION_K, n_rows, lead=lead, by_wording=config.rank_by_wording
                )
                closeness = 0.0
                if neighbours is not None:
                    closeness = neighbours.closeness(
                        inputs.descriptors[i], int(np.argmax(posterior))
                    )
                seen.top_of[i] = len(seen.shown) if ranked else None
                for key, _ in ranked:
                    seen.shown.append(
                        ShownMeaning(
                            table.evidence(key, weights), float(posterior.max()), closeness
                        )
                    )
                    # Right if mostly said of the segment's symbol, or said of the segment
                    # itself: two symbols may share a meaning ("walks" fast and slow), and a
                    # sentence the crowd wrote for this very segment describes it whichever
                    # symbol owns it.
                    seen.correct.append(labels.label_of(key) == truth or key in own)
    share = _vote_share(truth_chances, shares)
    shown, correct, top_of = held_out[share].shown, held_out[share].correct, held_out[share].top_of
    if not correct:
        return None, None, 0.0
    if len(shares) > 1:
        log.info(
            "nearest segments' vote: share %g (held-out tops right: %s)",
            share,
            ", ".join(f"{s:g}: {sum(held_out[s].top_right().values())}" for s in shares),
        )
    with_closeness = config.calibration_closeness and _uses_neighbours(config)
    calibration = MeaningCalibration(with_closeness=with_closeness).fit(shown, correct)
    log.info(
        "meaning probabilities calibrated on %d shown sentences (%.0f%% right)",
        len(correct),
        100.0 * float(np.mean(correct)),
    )
    probability = calibration.predict(shown)
    uncertainty = np.full(len(inputs.segment_features), np.nan)
    for i, top in top_of.items():
        uncertainty[i] = 1.0 if top is None else 1.0 - float(probability[top])
    return calibration, uncertainty, share


@dataclass
class _HeldOutShown:
    """What the held-out folds showed under one share of the nearest segments' vote: every
    shown meaning, whether it was right, and each held-out segment's top (index in shown)."""

    shown: list[ShownMeaning] = field(default_factory=list)
    correct: list[bool] = field(default_factory=list)
    top_of: dict[int, int | None] = field(default_factory=dict)

    def top_right(self) -> dict[int, bool]:
        """Per held-out segment, whether its top sentence was right."""
        return {i: top is not None and self.correct[top] for i, top in self.top_of.items()}


def _vote_share(truth_chances: Sequence[tuple[float, float]], shares: Sequence[float]) -> float:
    """The share (of ``shares``) under which the held-out segments' own symbols are most likely:
    max over s of sum_i log((1 - s) * recognised_i + s * vote_i), the mixture weight of a
    stacked model, fitted on held-out data as the temperatures are. Ties go to the smaller."""
    if not truth_chances:
        return 0.0
    chances = np.asarray(truth_chances, dtype=float)

    def log_likelihood(share: float) -> float:
        mixed = (1.0 - share) * chances[:, 0] + share * chances[:, 1]
        return float(np.log(np.maximum(mixed, 1e-12)).sum())

    return max(sorted(shares), key=lambda share: (round(log_likelihood(share), 9), -share))
