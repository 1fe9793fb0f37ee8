"""The whole learner: motion features in, ranked sentences out.

`Describer` is fitted from (segment features, sentences) pairs (`Describer.fit`; how, in
`app.learning._describer_fit`), recognises the motion symbol(s) of a new segment and ranks the
k most likely sentences (`Describer.describe`). Its hyperparameters and presets are in
`app.learning.describer_config`, its arrays for the model file in `_describer_arrays`.
"""

from __future__ import annotations

import dataclasses
import logging
from collections import Counter
from collections.abc import Callable, Container, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from app.learning._describer_arrays import modules_from_arrays, modules_to_arrays
from app.learning._describer_fit import FittedModules, WarmStart, fit_modules
from app.learning._recognise import model_input, recognition_scores
from app.learning.describer_config import DescriberConfig
from app.learning.meanings import MeaningTable, ShownMeaning
from app.learning.neighbours import among_scored, blend, lead_rows
from app.learning.phrasing import FUNCTION_WORDS, meaning_key, split_subject, stem
from app.learning.recognition import softmax
from app.learning.text import tokenize
from app.motion.descriptors import segment_descriptor

if TYPE_CHECKING:
    from app.learning.search import ScoredSentence

# WarmStart is defined with the fitting code and is part of `Describer.fit`'s signature.
__all__ = ["Describer", "Description", "WarmStart"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Description:
    """Result of describing one segment.

    ``sentences`` are (text, probability that the sentence describes the motion), best first:
    the first is the crowd's most common description of the most probable symbol, the rest
    follow by how likely the crowd would say them, one per meaning. ``symbols`` are
    (symbol, HMM log-likelihood) and ``weights`` their probabilities, most probable first.
    ``not_sure``: the top sentence is less likely right than ``config.sure_probability``, or
    the second says another symbol's meaning and is within ``config.contradiction_margin``.
    """

    sentences: list[tuple[str, float]]
    symbols: list[tuple[int, float]]
    weights: list[float]
    not_sure: bool = False

    @property
    def uncertainty(self) -> float:
        """1 - the probability that the top sentence describes the motion (1 without one):
        what the ``uncertain`` task strategy asks the crowd about first."""
        if not self.sentences:
            return 1.0
        return float(min(1.0, max(0.0, 1.0 - self.sentences[0][1])))


@dataclass(frozen=True)
class _Evidence:
    """The table meanings are ranked and scored from, its rows' weights for one motion, how
    many rows to read, and each row's symbol (None: the rows are the symbols)."""

    table: MeaningTable
    weights: np.ndarray
    n_rows: int
    row_symbol: np.ndarray | None
    descriptor: np.ndarray | None = None  # the motion's (with neighbours)

    def lead_rows(self) -> set[int] | None:
        """Rows that choose the first meaning: the segments of the symbol whose rows weigh most,
        the most probable one (None: the rows are symbols, and the most probable one leads)."""
        if self.row_symbol is None:
            return None
        return lead_rows(self.row_symbol, self.weights)

    def owner_symbol(self, meaning: tuple[str, ...]) -> int | None:
        """The symbol contributing most to the meaning's evidence."""
        row = self.table.strongest_owner(meaning, self.weights)
        if row is None or self.row_symbol is None:
            return row
        return int(self.row_symbol[row])


class Describer:
    """The whole learner, an estimator like `HMMBank`: hyperparameters in ``__init__``, `fit`
    learns every module from (segment features, sentences) pairs, `describe` recognises the
    motion symbol(s) of a new segment and ranks the k most likely sentences.

    Parameters
    ----------
    config : DescriberConfig
        Every hyperparameter of the learner (``PRESETS`` holds the named ones).
    fps : float
        Frame rate of the features given to `fit` and `describe`.
    random_state : int
        Seeds the HMM fits, the latent model and the calibration folds.
    n_jobs, scheduler_address, progress
        How the HMM bank is fitted (joblib workers, or a Dask scheduler; a progress bar).

    Attributes
    ----------
    normaliser, bank, descriptor_model, rocket
        The front end and the recognisers (HMM bank, motion descriptors, MiniRocket).
    language, ngram, vocabulary
        The motion language module P(word | symbol) and the word n-gram model.
    symbol_sentences, symbol_segments, phrases, meanings, subjects
        What the crowd said of each symbol, which training segments it holds, its phrases by
        meaning, and the subject phrases ("a person", "he") learnt from the sentences.
    temperature, calibration
        How recognition scores become probabilities, fitted on held-out folds.
    held_out_uncertainty
        Per training segment, 1 - the calibrated probability of the top sentence its
        calibration fold (a model without it) gave it; NaN where none could; None without folds.
    """

    def __init__(
        self,
        config: DescriberConfig | None = None,
        *,
        fps: float = 15.0,
        random_state: int = 0,
        n_jobs: int = 1,
        scheduler_address: str | None = None,
        progress: bool = False,
    ) -> None:
        self.config = config if config is not None else DescriberConfig()
        self.fps = fps
        self.random_state = random_state
        self.n_jobs = n_jobs
        self.scheduler_address = scheduler_address
        self.progress = progress

    def fit(
        self,
        segment_features: Sequence[np.ndarray],
        segment_sentences: Sequence[Sequence[str]],
        *,
        groups: Sequence[str] | None = None,
        bank_reuse: Mapping[str, Mapping[str, np.ndarray]] | None = None,
        warm_start: WarmStart | None = None,
        on_progress: Callable[[str, float], None] | None = None,
    ) -> Describer:
        """Learn every module from segments and the sentences written for them.

        Parameters
        ----------
        segment_features : per segment, features of shape (n_frames_i, n_features) at ``fps``
        segment_sentences : per segment, its sentences as typed
        groups : per segment, its clip or recording session (held-out calibration folds keep
            a group's segments together); None treats every segment as its own group
        bank_reuse : earlier HMM fits by fit key (`HMMBank.fit`'s ``reuse``), for the bank
            and the calibration folds' banks; a mutable mapping is a fit cache, and every HMM
            fitted here is added to it
        warm_start : an earlier model (`WarmStart`): the HMM of a symbol whose segments
            changed starts from the earlier symbol that held most of them, and runs
            ``config.warm_iter`` iterations (see `warm_start_from`)
        on_progress : called with (stage, fraction done): ``"fit HMMs"`` after each symbol,
            ``"language"`` at the start (0) and end (1) of the language modules

        Returns
        -------
        self : Describer
        """
        self._set_fitted(
            fit_modules(
                segment_features,
                segment_sentences,
                self.config,
                fps=self.fps,
                groups=groups,
                random_state=self.random_state,
                n_jobs=self.n_jobs,
                scheduler_address=self.scheduler_address,
                progress=self.progress,
                bank_reuse=bank_reuse,
                warm_start=warm_start,
                on_progress=on_progress,
            )
        )
        return self

    def warm_start_from(self, symbol_of_segment: Sequence[int | None]) -> WarmStart:
        """This fitted describer as the start of a new fit whose segment ``i`` this one held in
        symbol ``symbol_of_segment[i]`` (None: a segment it never saw)."""
        return WarmStart(self.normaliser, self.bank, self.config, self.fps, symbol_of_segment)

    def _set_fitted(self, modules: FittedModules) -> None:
        self.normaliser = modules.normaliser
        self.bank = modules.bank
        self.language = modules.language
        self.ngram = modules.ngram
        self.vocabulary = modules.vocabulary
        self.symbol_sentences = modules.symbol_sentences
        self.symbol_segments = modules.symbol_segments
        self.descriptor_model = modules.descriptor_model
        self.rocket = modules.rocket
        self.temperature = modules.temperature
        self.phrases = modules.phrases or [[] for _ in modules.symbol_sentences]
        self.subjects = modules.subjects
        self.calibration = modules.calibration
        self.held_out_uncertainty = modules.held_out_uncertainty
        self.meanings = MeaningTable(
            self.phrases, lambda rest: meaning_key(self.vocabulary.decode(rest))
        )
        # With neighbours, meanings are weighed per training segment (neighbours.py).
        self.neighbours = modules.neighbours
        self.segment_phrases = modules.segment_phrases
        self.segment_meanings = (
            MeaningTable(
                modules.segment_phrases, lambda rest: meaning_key(self.vocabulary.decode(rest))
            )
            if modules.neighbours is not None and modules.segment_phrases is not None
            else None
        )

    @property
    def n_symbols(self) -> int:
        return len(self.symbol_sentences)

    # -- recognition ---------------------------------------------------------------------------
    def symbol_log_likelihoods(self, features: np.ndarray) -> np.ndarray:
        """log P(segment | symbol) under every symbol's HMM, shape (n_symbols,).

        With a bank of at least ``config.prefilter_from`` symbols and more than
        ``config.shortlist``, only the shortlisted symbols are scored; the others are -inf.
        """
        config = self.config
        return self.bank.score(
            model_input(features, self.normaliser, config, self.fps),
            shortlist=config.shortlist if self._prefiltered() else None,
            prefilter_states=config.prefilter_states or None,
        )

    def _prefiltered(self) -> bool:
        """Whether recognition scores a shortlist of the bank (see `symbol_log_likelihoods`)."""
        config = self.config
        return bool(config.shortlist) and self.bank.n_symbols_ >= max(
            config.prefilter_from, config.shortlist + 1
        )

    def symbol_posterior(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(HMM log-likelihoods, probability of each symbol), both shape (n_symbols,)."""
        log_likelihoods = self.symbol_log_likelihoods(features)
        return log_likelihoods, self._posterior(log_likelihoods, features)

    def _descriptor(self, features: np.ndarray) -> np.ndarray | None:
        """The motion's segment descriptor, once per describe, for the descriptor model, the
        neighbours and their vote (None when the model has none of them)."""
        if self.descriptor_model is None and self.neighbours is None:
            return None
        return segment_descriptor(features, self.fps)

    def _posterior(
        self,
        log_likelihoods: np.ndarray,
        features: np.ndarray,
        descriptor: np.ndarray | None = None,
    ) -> np.ndarray:
        if descriptor is None:
            descriptor = self._descriptor(features)
        scores = recognition_scores(
            log_likelihoods,
            features,
            self.descriptor_model,
            self.config,
            self.fps,
            self.rocket,
            descriptor=descriptor,
        )
        if not self.config.soft_recognition:
            hard = np.zeros(len(scores))
            hard[int(np.argmax(scores))] = 1.0
            return hard
        temperature = self.temperature
        if self.config.sentences == "search":
            temperature = self.config.posterior_scale
        posterior = softmax(scores, temperature)
        if self.neighbours is not None and self.neighbours.anywhere_share > 0.0:
            assert descriptor is not None  # the neighbours need it
            # The nearest training segments' vote, with the share the held-out folds chose.
            vote = among_scored(self.neighbours.vote(descriptor, self.n_symbols), scores)
            posterior = blend(posterior, vote, self.neighbours.anywhere_share)
        return posterior

    def symbol_weights(
        self, log_likelihoods: np.ndarray, n_frames: int
    ) -> tuple[np.ndarray, np.ndarray]:
        """The eq. (26) search's symbols and weights from HMM log-likelihoods alone (paper)."""
        order = np.argsort(-log_likelihoods, kind="stable")
        if not self.config.soft_recognition:
            return order[:1], np.ones(1)
        top = order[: self.config.n_mix_symbols]
        # HMM log-likelihoods grow with length and are overconfident; compare them per frame.
        gap = (log_likelihoods[top] - log_likelihoods[top[0]]) / max(n_frames, 1)
        weights = np.exp(self.config.posterior_scale * gap)
        return top, weights / weights.sum()

    # -- description ---------------------------------------------------------------------------
    def describe(
        self,
        features: np.ndarray,
        k: int = 5,
        *,
        subject: str | None = None,
        visible: Container[tuple[str, ...]] | None = None,
    ) -> Description:
        """Top-k sentences for one segment's features, shape (n_frames, n_features).

        ``subject`` (e.g. "she") replaces each sentence's subject; without it a sentence keeps
        the subject the crowd wrote most often with it. ``visible``: only sentences whose
        meaning (:meth:`meaning`) is in it, and none made up by the search (so possibly fewer
        than k); for callers who may see only what enough of the crowd said.
        """
        if k < 1:
            raise ValueError(f"k must be at least 1 (got {k})")
        features = np.asarray(features, dtype=float)
        log_likelihoods = self.symbol_log_likelihoods(features)
        if self.config.sentences == "search":
            symbols, weights = self.symbol_weights(log_likelihoods, len(features))
            ranked = self.rank_sentences(symbols, weights, k)
            texts = [self._with_subject(self.vocabulary.decode(s.ids), subject) for s in ranked]
            if visible is not None:
                texts = [text for text in texts if self.meaning(text) in visible]
            posterior = np.zeros(self.n_symbols)
            posterior[symbols] = weights
            listed = np.argsort(-log_likelihoods, kind="stable")[: max(k, len(symbols))]
            return self._description(texts, posterior, log_likelihoods, listed)
        descriptor = self._descriptor(features)
        posterior = self._posterior(log_likelihoods, features, descriptor)
        evidence = self._evidence(posterior, descriptor)
        texts = self._consensus(posterior, evidence, k, subject, visible)
        listed = np.argsort(-posterior, kind="stable")[: max(k, self.config.n_mix_symbols)]
        return self._description(texts, posterior, log_likelihoods, listed, evidence)

    def _evidence(self, posterior: np.ndarray, descriptor: np.ndarray | None) -> _Evidence:
        """Where meanings get their evidence: the symbols' crowds weighed by the posterior, or
        with neighbours the probable symbols' segments weighed by closeness to ``descriptor``
        (the motion's, `_descriptor`)."""
        if self.neighbours is None or self.segment_meanings is None or descriptor is None:
            return self._symbol_evidence(posterior)
        weights = self.neighbours.posterior(posterior, descriptor, self.config.n_mix_symbols)
        return _Evidence(
            self.segment_meanings,
            weights,
            int(np.count_nonzero(weights)),
            self.neighbours.symbols,
            descriptor,
        )

    def _symbol_evidence(self, posterior: np.ndarray) -> _Evidence:
        """Meanings weighed by the symbols' crowds alone."""
        return _Evidence(self.meanings, posterior, self.config.n_mix_symbols, None)

    def _description(
        self,
        texts: list[str],
        posterior: np.ndarray,
        log_likelihoods: np.ndarray,
        listed: np.ndarray,
        evidence: _Evidence | None = None,
    ) -> Description:
        listed = listed[np.isfinite(log_likelihoods[listed])]  # not the prefilter's rejects
        if evidence is None:
            evidence = self._symbol_evidence(posterior)
        sentences = [(text, self._probability(text, evidence, posterior)) for text in texts]
        return Description(
            sentences=sentences,
            symbols=[(int(i), float(log_likelihoods[i])) for i in listed],
            weights=[float(posterior[i]) for i in listed],
            not_sure=self._not_sure(sentences, evidence),
        )

    def _not_sure(self, sentences: list[tuple[str, float]], evidence: _Evidence) -> bool:
        """The top sentence is more likely wrong than right, or the next one, said by another
        symbol's crowd (a different motion), is nearly as likely."""
        if not sentences or sentences[0][1] < self.config.sure_probability:
            return True
        if len(sentences) < 2:
            return False
        (first, p_first), (second, p_second) = sentences[0], sentences[1]
        owner = evidence.owner_symbol(self.meaning(first))
        other = evidence.owner_symbol(self.meaning(second))
        contradicts = other is not None and other != owner
        return contradicts and p_first - p_second < self.config.contradiction_margin

    def meaning(self, text: str) -> tuple[str, ...]:
        """What a sentence says, apart from its subject and wording (``meaning_key``): the key
        under which sentences of the same meaning count as one."""
        _, rest = split_subject(tokenize(text), self.subjects)
        return meaning_key(rest)

    def probability(self, text: str, posterior: np.ndarray) -> float:
        """P(the sentence describes the motion), from its meaning's evidence
        (``MeaningTable.evidence``) through the held-out calibration; 0 for a sentence whose
        meaning no training segment's crowd said."""
        return self._probability(text, self._symbol_evidence(posterior), posterior)

    def _probability(self, text: str, evidence: _Evidence, posterior: np.ndarray) -> float:
        found = evidence.table.evidence(self.meaning(text), evidence.weights)
        if found <= 0.0:
            return 0.0
        if self.calibration is None:
            return found
        closeness = 0.0
        if self.calibration.with_closeness and evidence.descriptor is not None:
            assert self.neighbours is not None
            closeness = self.neighbours.closeness(evidence.descriptor, int(np.argmax(posterior)))
        shown = ShownMeaning(found, float(posterior.max()), closeness)
        return float(self.calibration.predict([shown])[0])

    def predicate(self, text: str) -> str | None:
        """The sentence after its subject ("a person walks" -> "walks"), for another subject to
        stand before it; None when it has no subject the crowd uses."""
        found, rest = split_subject(tokenize(text), self.subjects)
        return " ".join(rest) if found and rest else None

    def _with_subject(self, words: Sequence[str], subject: str | None) -> str:
        """The sentence with its subject replaced by ``subject`` (when it has one)."""
        found, rest = split_subject(words, self.subjects)
        if subject is None or not found:
            return " ".join(words)
        return " ".join([*tokenize(subject), *rest])

    def _consensus(
        self,
        posterior: np.ndarray,
        evidence: _Evidence,
        k: int,
        subject: str | None,
        visible: Container[tuple[str, ...]] | None = None,
    ) -> list[str]:
        """The crowd's descriptions of the probable symbols, one per meaning (only those in
        ``visible``, when given, and then none made up by the search).

        The ranking is ``MeaningTable.rank``'s; each meaning is written the way the crowd wrote
        it most often (its heaviest phrase).
        """
        ranked = evidence.table.rank(
            evidence.weights,
            k,
            evidence.n_rows,
            visible,
            evidence.lead_rows(),
            by_wording=self.config.rank_by_wording,
            whole_sentence=subject is None,  # an asked subject replaces the crowd's
        )
        if evidence.row_symbol is not None:
            # Rows are single segments: write each meaning as the whole crowd wrote it most
            # often, not as the few sentences of the nearest segment happen to word it.
            wording = self.meanings.usual_wording(
                whole_sentence=self.config.rank_by_wording and subject is None
            )
            ranked = [(key, wording.get(key, phrase)) for key, phrase in ranked]
        chosen: list[str] = []
        for _, phrase in ranked:
            usual = self.vocabulary.decode(phrase.subject)
            # The asked subject replaces the crowd's; a phrase written without one stays as is.
            subject_words = tokenize(subject) if subject and usual else usual
            chosen.append(" ".join([*subject_words, *self.vocabulary.decode(phrase.rest)]))
        if len(chosen) < k and visible is None:
            seen = {key for key, _ in ranked}
            chosen += self._generated(posterior, k - len(chosen), seen, subject)
        return chosen

    def _generated(
        self, posterior: np.ndarray, n: int, seen: set[tuple[str, ...]], subject: str | None
    ) -> list[str]:
        """New sentences from the eq. (26) search, when the crowd's give fewer than k meanings.

        A sentence repeating a word stem (a splice of two sentences: "kicks forward with the
        right kicks ...") or repeating a meaning already listed is dropped.
        """
        order = np.argsort(-posterior, kind="stable")[: self.config.n_mix_symbols]
        weights = posterior[order] / max(posterior[order].sum(), 1e-300)
        extra = []
        for sentence in self.rank_sentences(order, weights, 4 * n, with_training=False):
            words = self.vocabulary.decode(sentence.ids)
            _, rest = split_subject(words, self.subjects)
            key = meaning_key(rest)
            stemmed = [stem(w) for w in words if w not in FUNCTION_WORDS]
            if not rest or key in seen or len(set(stemmed)) < len(stemmed):
                continue
            seen.add(key)
            extra.append(self._with_subject(words, subject) if subject else " ".join(words))
            if len(extra) == n:
                break
        return extra

    def rank_sentences(
        self, symbols: np.ndarray, weights: np.ndarray, k: int, *, with_training: bool = True
    ) -> list[ScoredSentence]:
        """Eq. (26) search for the weighted symbols, merged with their training sentences."""
        # numba compiles the search's kernels: only configurations that generate pay for it.
        from app.learning.search import k_best_sentences, rerank_candidates

        config = self.config
        # log P(w | mixture) = log sum_l weight_l P(w | l), from the weighted symbols' rows only
        log_p_word = np.log(np.maximum(weights @ self.language.word_given_symbol(symbols), 1e-300))
        generated = k_best_sentences(
            log_p_word,
            self.ngram,
            k,
            max_words=config.max_words,
            min_words=config.min_words,
            length_normalise=config.length_normalise,
        )
        if not (config.use_training_sentences and with_training):
            return generated[:k]
        # How often the crowd said each sentence for these symbols, mixed by weight.
        frequency: Counter[tuple[int, ...]] = Counter()
        for symbol, weight in zip(symbols.tolist(), weights.tolist(), strict=True):
            table = self.symbol_sentences[symbol]
            total = sum(table.values())
            for ids, count in table.items():
                frequency[ids] += weight * count / total
        candidates = list(frequency)
        rescored = rerank_candidates(
            candidates, log_p_word, self.ngram, length_normalise=config.length_normalise
        )
        floor = np.log(1e-3)
        merged: dict[tuple[int, ...], ScoredSentence] = {}
        for s in list(rescored) + list(generated):
            bonus = config.retrieval_weight * max(np.log(frequency.get(s.ids, 0.0) + 1e-12), floor)
            scored = dataclasses.replace(s, score=s.score + bonus)
            if s.ids not in merged or merged[s.ids].score < scored.score:
                merged[s.ids] = scored
        return sorted(merged.values(), key=lambda s: -s.score)[:k]

    # -- serialisation: plain arrays only, see app/training/model_file.py ---------------------
    def to_arrays(self) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """Plain arrays and a JSON-able manifest (the input of `from_arrays`)."""
        modules = FittedModules(
            self.normaliser,
            self.bank,
            self.language,
            self.ngram,
            self.vocabulary,
            self.symbol_sentences,
            self.symbol_segments,
            descriptor_model=self.descriptor_model,
            rocket=self.rocket,
            temperature=self.temperature,
            phrases=self.phrases,
            subjects=self.subjects,
            calibration=self.calibration,
            neighbours=self.neighbours,
            segment_phrases=self.segment_phrases,
            held_out_uncertainty=self.held_out_uncertainty,
        )
        prefilter = self._prefiltered() and not self.config.prefilter_states
        return modules_to_arrays(self.config, self.fps, modules, prefilter=prefilter)

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> Describer:
        """A fitted describer from what `to_arrays` gave."""
        config, fps, modules = modules_from_arrays(arrays, meta)
        describer = cls(config, fps=fps)
        describer._set_fitted(modules)
        return describer
