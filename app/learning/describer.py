"""The whole learner: motion features in, ranked sentences out.

``fit_describer`` trains every module from (segment features, sentences) pairs; a ``Describer``
recognises the motion symbol(s) of a new segment and searches the k most likely sentences. Two
presets: ``paper`` is the 2015 method (a symbol per segment, bigram without an end token, hard
recognition, the k-best search alone); ``default`` is our best (symbols pooled from agreeing
sentences, normalised features, Kneser-Ney trigram with an end token and length normalisation,
soft recognition, and the training sentences of the recognised symbols as extra candidates).
"""

from __future__ import annotations

import dataclasses
import logging
from collections import Counter
from collections.abc import Callable, Container, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from app.learning.evaluation import LabelIndex
from app.learning.grouping import GROUPINGS, group_segments, split_by_words_and_motion
from app.learning.hmm_bank import TOPOLOGIES, HMMBank
from app.learning.latent import MotionLanguageModel
from app.learning.meanings import (
    MeaningCalibration,
    MeaningTable,
    Phrase,
    ShownMeaning,
    phrase_tables,
)
from app.learning.ngram import NGramModel
from app.learning.normalise import DiscriminantProjection, PoseNormaliser
from app.learning.phrasing import (
    DEFAULT_SUBJECT_SEEDS,
    FUNCTION_WORDS,
    learn_subject_phrases,
    meaning_key,
    split_subject,
    stem,
    stems,
)
from app.learning.recognition import (
    RECOGNITIONS,
    DescriptorModel,
    RocketExpert,
    fit_temperature,
    rank_fusion,
    softmax,
)
from app.learning.text import Vocabulary, tokenize
from app.motion.descriptors import (
    DESCRIPTOR_NAMES,
    DESCRIPTOR_RESOLUTION,
    segment_descriptor,
    with_trajectory,
)

if TYPE_CHECKING:
    from app.learning.search import ScoredSentence

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class DescriberConfig:
    """Every hyperparameter of the learner; ``PRESETS`` holds the named ones."""

    name: str = "default"
    # Features ahead of the HMMs.
    remove_sequence_mean: bool = False  # helped the prototype's data, hurt ours (docs/accuracy.md)
    pca_components: int | None = 24
    # "pca": whitened principal directions; "discriminant": the directions that tell the motion
    # symbols apart (normalise.DiscriminantProjection).
    front_end: str = "discriminant"
    discriminant_shrinkage: float = 0.1
    # Append turn and travel since the segment's first frame (motion.descriptors.trajectory).
    trajectory: bool = True
    # Motion symbols (grouping.py): "per-segment" (paper), "sentences", "words-motion".
    grouping: str = "words-motion"
    grouping_threshold: float = 0.6  # "sentences" only
    split_alpha: float = 0.01  # "words-motion": significance of a split
    split_word_share: float = 1.0 / 3.0  # share of a segment's sentences that use the word
    split_min_side: int = 3  # segments each side of a split keeps
    # Moderated motion tests (grouping.py): pseudo degrees of freedom of the usual within-symbol
    # spread; 0 = plain t-tests, which cannot tell two single segments apart.
    split_prior_df: float = 0.0
    # Subject phrases the task uses; the crowd's own are learnt from these (phrasing.py).
    subject_seeds: tuple[str, ...] = DEFAULT_SUBJECT_SEEDS
    # HMM bank: "left-to-right" (the paper's), "left-to-right-skip" or "ergodic".
    topology: str = "left-to-right"
    n_states: int = 10
    n_iter: int = 15
    # Variance floor in the front end's units (unit variance over the training frames): a broad
    # floor stops states fitted to a few performances from being overconfident on new ones.
    min_covar: float = 1.0
    # Recognition runs the forward pass only for the symbols the bank's prefilter ranks in the
    # top `shortlist` (HMMBank.prefilter: best emission path over a few frames); the rest are
    # not candidates. Only banks of at least `prefilter_from` symbols (and more than
    # `shortlist`) are prefiltered: below ~2,000 symbols the prefilter and the shortlist's
    # forward pass cost more than scoring every symbol (docs/performance.md). 0 turns it off.
    shortlist: int = 500
    prefilter_from: int = 3000
    # The prefilter merges each symbol's states into this many groups (HMMBank.prefilter's
    # `states`: ~states / n_states of its cost, an approximation of its bound); 0 keeps all.
    # Off: merged states dropped the best symbol of 9-46 of 60 clips played faster or slower
    # than their segment, where every state kept dropped none (docs/performance.md).
    prefilter_states: int = 0
    # Motion language module.
    n_latent: int = 30
    latent_iter: int = 200
    # Natural language module.
    ngram_order: int = 3
    smoothing: str = "kneser_ney"
    end_token: bool = True
    # Recognition (recognition.py): "hmm", "descriptor" or "fused" (rank fusion of both).
    recognition: str = "fused"
    # "fused" only: a third expert, the nearest training segments in MiniRocket's embedding
    # (recognition.RocketExpert), ranked beside the HMMs and the descriptors.
    rocket_expert: bool = False
    # Clip-grouped folds that fit the probability temperature T of softmax(T * fused ranks);
    # 0 keeps T = 1. Folds of the training clips share their recording sessions, so the fitted T
    # trusted the HMMs too much on new sessions: T = 1 was better calibrated on every dev set
    # (docs/accuracy.md), and training is 4x cheaper without the folds.
    calibration_folds: int = 0
    # Sentences: "consensus" ranks what the crowd said for the recognised symbols;
    # "search" is eq. (26) (with the symbols' training sentences as extra candidates when
    # use_training_sentences), the paper's and our previous default.
    sentences: str = "consensus"
    soft_recognition: bool = True
    n_mix_symbols: int = 5
    posterior_scale: float = 1.0  # "search": weights ~ exp(scale * per-frame log-lik. gap)
    use_training_sentences: bool = True
    retrieval_weight: float = 1.0
    min_words: int = 0
    max_words: int = 20
    length_normalise: bool = True
    # Session-grouped folds inside the training set that fit the meaning probabilities
    # (meanings.MeaningCalibration); 0 shows the uncalibrated evidence.
    probability_folds: int = 5
    # Describe says "not sure" when the top sentence is less likely right than this, or when
    # the second contradicts it (another symbol's meaning) and is within this margin of it.
    sure_probability: float = 0.5
    contradiction_margin: float = 0.1

    def replace(self, **changes: Any) -> DescriberConfig:
        return dataclasses.replace(self, **changes)


PRESETS: dict[str, DescriberConfig] = {
    "paper": DescriberConfig(
        name="paper",
        remove_sequence_mean=False,
        pca_components=None,
        front_end="pca",
        trajectory=False,
        min_covar=1e-3,
        n_states=20,
        grouping="per-segment",
        ngram_order=2,
        smoothing="mle",
        end_token=False,
        recognition="hmm",
        calibration_folds=0,
        sentences="search",
        soft_recognition=False,
        n_mix_symbols=1,
        use_training_sentences=False,
        min_words=3,
        length_normalise=False,
    ),
    # The default before symbols came from words and motion (2026-12-14): TF-IDF sentence groups
    # cut at 0.6, whitened PCA, HMMs alone, eq. (26) search with the training sentences.
    "sentence-groups": DescriberConfig(
        name="sentence-groups",
        front_end="pca",
        trajectory=False,
        grouping="sentences",
        n_states=20,
        min_covar=2.0,
        recognition="hmm",
        calibration_folds=0,
        sentences="search",
        n_mix_symbols=3,
    ),
    "default": DescriberConfig(),
}
FRONT_ENDS = frozenset({"pca", "discriminant"})
SENTENCE_METHODS = frozenset({"consensus", "search"})


def _check_config(config: DescriberConfig) -> None:
    if config.front_end not in FRONT_ENDS:
        raise ValueError(
            f"front_end must be one of {sorted(FRONT_ENDS)} (got {config.front_end!r})"
        )
    if config.recognition not in RECOGNITIONS:
        raise ValueError(
            f"recognition must be one of {sorted(RECOGNITIONS)} (got {config.recognition!r})"
        )
    if config.sentences not in SENTENCE_METHODS:
        raise ValueError(
            f"sentences must be one of {sorted(SENTENCE_METHODS)} (got {config.sentences!r})"
        )
    if config.topology not in TOPOLOGIES:
        raise ValueError(f"topology must be one of {sorted(TOPOLOGIES)} (got {config.topology!r})")
    if config.grouping not in GROUPINGS:
        raise ValueError(f"grouping must be one of {sorted(GROUPINGS)} (got {config.grouping!r})")
    if isinstance(config.shortlist, bool) or not (
        isinstance(config.shortlist, int) and config.shortlist >= 0
    ):
        raise ValueError(f"shortlist must be an int >= 0 (got {config.shortlist!r})")
    if isinstance(config.prefilter_from, bool) or not (
        isinstance(config.prefilter_from, int) and config.prefilter_from >= 0
    ):
        raise ValueError(f"prefilter_from must be an int >= 0 (got {config.prefilter_from!r})")
    if isinstance(config.prefilter_states, bool) or not (
        isinstance(config.prefilter_states, int) and config.prefilter_states >= 0
    ):
        raise ValueError(f"prefilter_states must be an int >= 0 (got {config.prefilter_states!r})")
    if not (isinstance(config.split_prior_df, int | float) and config.split_prior_df >= 0):
        raise ValueError(f"split_prior_df must be a number >= 0 (got {config.split_prior_df!r})")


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


def _model_input(
    features: np.ndarray,
    normaliser: PoseNormaliser | DiscriminantProjection,
    config: DescriberConfig,
    fps: float,
) -> np.ndarray:
    """What the HMMs see: the features (with the trajectory) through the front end."""
    if config.trajectory:
        features = with_trajectory(features, fps)
    return normaliser.transform(features)


def _recognition_scores(
    log_likelihoods: np.ndarray,
    features: np.ndarray,
    descriptor_model: DescriptorModel | None,
    config: DescriberConfig,
    fps: float,
    rocket: RocketExpert | None = None,
) -> np.ndarray:
    """One score per symbol (higher = more likely) from the configured experts.

    Symbols whose log-likelihood is -inf (left out by the bank's prefilter) score -inf: the
    experts rank the shortlisted symbols among themselves.
    """
    per_frame: np.ndarray = log_likelihoods / max(len(features), 1)
    if config.recognition == "hmm" or descriptor_model is None:
        return per_frame
    descriptor = descriptor_model.score(segment_descriptor(features, fps))
    more = [rocket.score(features)] if rocket is not None and config.recognition == "fused" else []
    scored = np.isfinite(log_likelihoods)
    if scored.all() and config.recognition == "descriptor":
        return descriptor
    if scored.all():
        return rank_fusion(per_frame, descriptor, *more)
    scores = np.full(len(log_likelihoods), -np.inf)
    if config.recognition == "descriptor":
        scores[scored] = descriptor[scored]
    else:
        scores[scored] = rank_fusion(
            per_frame[scored], descriptor[scored], *(m[scored] for m in more)
        )
    return scores


class Describer:
    """A fitted learner. Build it with ``fit_describer`` or ``Describer.from_arrays``."""

    def __init__(
        self,
        config: DescriberConfig,
        normaliser: PoseNormaliser | DiscriminantProjection,
        bank: HMMBank,
        language: MotionLanguageModel,
        ngram: NGramModel,
        vocabulary: Vocabulary,
        symbol_sentences: list[Counter[tuple[int, ...]]],
        symbol_segments: list[list[int]],
        *,
        fps: float = 15.0,
        descriptor_model: DescriptorModel | None = None,
        rocket: RocketExpert | None = None,
        temperature: float = 1.0,
        phrases: list[list[Phrase]] | None = None,
        subjects: frozenset[tuple[str, ...]] = frozenset(),
        calibration: MeaningCalibration | None = None,
    ) -> None:
        self.config = config
        self.normaliser = normaliser
        self.bank = bank
        self.language = language
        self.ngram = ngram
        self.vocabulary = vocabulary
        self.symbol_sentences = symbol_sentences
        self.symbol_segments = symbol_segments
        self.fps = fps
        self.descriptor_model = descriptor_model
        self.rocket = rocket
        self.temperature = temperature
        self.phrases = phrases or [[] for _ in symbol_sentences]
        self.subjects = subjects
        self.calibration = calibration
        self.meanings = MeaningTable(
            self.phrases, lambda rest: meaning_key(self.vocabulary.decode(rest))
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
            _model_input(features, self.normaliser, config, self.fps),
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

    def _posterior(self, log_likelihoods: np.ndarray, features: np.ndarray) -> np.ndarray:
        scores = _recognition_scores(
            log_likelihoods, features, self.descriptor_model, self.config, self.fps, self.rocket
        )
        if not self.config.soft_recognition:
            hard = np.zeros(len(scores))
            hard[int(np.argmax(scores))] = 1.0
            return hard
        temperature = self.temperature
        if self.config.sentences == "search":
            temperature = self.config.posterior_scale
        return softmax(scores, temperature)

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
        posterior = self._posterior(log_likelihoods, features)
        texts = self._consensus(posterior, k, subject, visible)
        listed = np.argsort(-posterior, kind="stable")[: max(k, self.config.n_mix_symbols)]
        return self._description(texts, posterior, log_likelihoods, listed)

    def _description(
        self,
        texts: list[str],
        posterior: np.ndarray,
        log_likelihoods: np.ndarray,
        listed: np.ndarray,
    ) -> Description:
        listed = listed[np.isfinite(log_likelihoods[listed])]  # not the prefilter's rejects
        sentences = [(text, self.probability(text, posterior)) for text in texts]
        return Description(
            sentences=sentences,
            symbols=[(int(i), float(log_likelihoods[i])) for i in listed],
            weights=[float(posterior[i]) for i in listed],
            not_sure=self._not_sure(sentences, posterior),
        )

    def _not_sure(self, sentences: list[tuple[str, float]], posterior: np.ndarray) -> bool:
        """The top sentence is more likely wrong than right, or the next one, said by another
        symbol's crowd (a different motion), is nearly as likely."""
        if not sentences or sentences[0][1] < self.config.sure_probability:
            return True
        if len(sentences) < 2:
            return False
        (first, p_first), (second, p_second) = sentences[0], sentences[1]
        owner = self.meanings.strongest_owner(self.meaning(first), posterior)
        other = self.meanings.strongest_owner(self.meaning(second), posterior)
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
        evidence = self.meanings.evidence(self.meaning(text), posterior)
        if evidence <= 0.0:
            return 0.0
        if self.calibration is None:
            return evidence
        shown = ShownMeaning(evidence, float(posterior.max()))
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
        k: int,
        subject: str | None,
        visible: Container[tuple[str, ...]] | None = None,
    ) -> list[str]:
        """The crowd's descriptions of the probable symbols, one per meaning (only those in
        ``visible``, when given, and then none made up by the search).

        The ranking is ``MeaningTable.rank``'s; each meaning is written the way the crowd wrote
        it most often (its heaviest phrase).
        """
        ranked = self.meanings.rank(posterior, k, self.config.n_mix_symbols, visible)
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
        arrays: dict[str, np.ndarray] = {}
        parts: list[tuple[str, dict[str, np.ndarray]]] = [
            ("normaliser", self.normaliser.to_arrays()),
            # A prefiltered bank's float32 weights travel in the file, so that processes which
            # memory-map it share them (app/training/model_file.py).
            (
                "bank",
                self.bank.to_arrays(
                    prefilter=self._prefiltered() and not self.config.prefilter_states
                ),
            ),
            ("language", self.language.to_arrays()),
            ("ngram", self.ngram.to_arrays()),
        ]
        if self.descriptor_model is not None:
            parts.append(("descriptor", self.descriptor_model.to_arrays()))
        if self.rocket is not None:
            parts.append(("rocket", self.rocket.to_arrays()))
        for prefix, part in parts:
            arrays.update({f"{prefix}.{name}": value for name, value in part.items()})
        flat_ids: list[int] = []
        lengths: list[int] = []
        owners: list[int] = []
        counts: list[int] = []
        for symbol, table in enumerate(self.symbol_sentences):
            for ids, count in table.items():
                flat_ids.extend(ids)
                lengths.append(len(ids))
                owners.append(symbol)
                counts.append(count)
        arrays["sentences.ids"] = np.array(flat_ids, dtype=np.int64)
        arrays["sentences.lengths"] = np.array(lengths, dtype=np.int64)
        arrays["sentences.symbol"] = np.array(owners, dtype=np.int64)
        arrays["sentences.count"] = np.array(counts, dtype=np.int64)
        rest_ids: list[int] = []
        subject_ids: list[int] = []
        rest_lengths: list[int] = []
        subject_lengths: list[int] = []
        phrase_owner: list[int] = []
        phrase_weight: list[float] = []
        phrase_support: list[float] = []
        for symbol, phrases in enumerate(self.phrases):
            for phrase in phrases:
                rest_ids.extend(phrase.rest)
                rest_lengths.append(len(phrase.rest))
                subject_ids.extend(phrase.subject)
                subject_lengths.append(len(phrase.subject))
                phrase_owner.append(symbol)
                phrase_weight.append(phrase.weight)
                phrase_support.append(phrase.support)
        arrays["phrases.rest_ids"] = np.array(rest_ids, dtype=np.int64)
        arrays["phrases.rest_lengths"] = np.array(rest_lengths, dtype=np.int64)
        arrays["phrases.subject_ids"] = np.array(subject_ids, dtype=np.int64)
        arrays["phrases.subject_lengths"] = np.array(subject_lengths, dtype=np.int64)
        arrays["phrases.symbol"] = np.array(phrase_owner, dtype=np.int64)
        arrays["phrases.weight"] = np.array(phrase_weight, dtype=np.float64)
        arrays["phrases.support"] = np.array(phrase_support, dtype=np.float64)
        if self.calibration is not None:
            arrays.update({f"calibration.{k}": v for k, v in self.calibration.to_arrays().items()})
        seg_owner = [s for s, members in enumerate(self.symbol_segments) for _ in members]
        arrays["segments.symbol"] = np.array(seg_owner, dtype=np.int64)
        arrays["segments.index"] = np.array(
            [m for members in self.symbol_segments for m in members], dtype=np.int64
        )
        config = dataclasses.asdict(self.config)
        config["subject_seeds"] = list(self.config.subject_seeds)
        meta = {
            "config": config,
            "vocabulary": list(self.vocabulary.words),
            "n_symbols": self.n_symbols,
            "fps": self.fps,
            "temperature": self.temperature,
            "subjects": sorted(" ".join(s) for s in self.subjects),
        }
        return arrays, meta

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> Describer:
        raw_config = dict(meta["config"])
        raw_config["subject_seeds"] = tuple(raw_config.get("subject_seeds", DEFAULT_SUBJECT_SEEDS))
        config = DescriberConfig(**raw_config)

        def part(prefix: str) -> dict[str, np.ndarray]:
            return {
                k[len(prefix) + 1 :]: v for k, v in arrays.items() if k.startswith(prefix + ".")
            }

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
        descriptor_model = (
            DescriptorModel.from_arrays(descriptor_arrays) if descriptor_arrays else None
        )
        rocket_arrays = part("rocket")
        rocket = RocketExpert.from_arrays(rocket_arrays) if rocket_arrays else None
        vocabulary = Vocabulary(tuple(meta["vocabulary"]))
        n_symbols = int(meta["n_symbols"])

        def runs(ids: np.ndarray, lengths: np.ndarray) -> list[tuple[int, ...]]:
            # Plain ints sliced from one list: a model of 15,000 symbols holds ~400,000 ids.
            flat, ends = ids.tolist(), np.cumsum(lengths).tolist()
            return [tuple(flat[e - n : e]) for e, n in zip(ends, lengths.tolist(), strict=True)]

        symbol_sentences: list[Counter[tuple[int, ...]]] = [Counter() for _ in range(n_symbols)]
        for ids, symbol, count in zip(
            runs(arrays["sentences.ids"], arrays["sentences.lengths"]),
            arrays["sentences.symbol"],
            arrays["sentences.count"],
            strict=True,
        ):
            symbol_sentences[int(symbol)][ids] = int(count)
        phrases: list[list[Phrase]] = [[] for _ in range(n_symbols)]
        # Models saved before supports were kept: every meaning counts as fully supported.
        supports = arrays.get("phrases.support", np.ones(len(arrays["phrases.weight"])))
        for rest, subject, symbol, weight, support in zip(
            runs(arrays["phrases.rest_ids"], arrays["phrases.rest_lengths"]),
            runs(arrays["phrases.subject_ids"], arrays["phrases.subject_lengths"]),
            arrays["phrases.symbol"],
            arrays["phrases.weight"],
            supports,
            strict=True,
        ):
            phrases[int(symbol)].append(Phrase(rest, subject, float(weight), float(support)))
        calibration_arrays = part("calibration")
        symbol_segments: list[list[int]] = [[] for _ in range(n_symbols)]
        for symbol, index in zip(arrays["segments.symbol"], arrays["segments.index"], strict=True):
            symbol_segments[int(symbol)].append(int(index))
        return cls(
            config,
            normaliser,
            bank,
            language,
            ngram,
            vocabulary,
            symbol_sentences,
            symbol_segments,
            fps=float(meta["fps"]),
            descriptor_model=descriptor_model,
            rocket=rocket,
            temperature=float(meta["temperature"]),
            phrases=phrases,
            subjects=frozenset(tuple(s.split()) for s in meta["subjects"]),
            calibration=(
                MeaningCalibration.from_arrays(calibration_arrays) if calibration_arrays else None
            ),
        )


# ---------------------------------------------------------------------------------- fitting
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
    bank_reuse: Mapping[str, Mapping[str, np.ndarray]] | None,
    on_symbol: Callable[[int, int], None] | None,
) -> tuple[PoseNormaliser | DiscriminantProjection, HMMBank, DescriptorModel, RocketExpert | None]:
    """The front end, the HMM bank, the descriptor model and (when configured) the MiniRocket
    expert for fixed symbols."""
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
        reuse=bank_reuse,
        on_symbol=on_symbol,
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


def _held_out_folds(
    segment_features: Sequence[np.ndarray],
    descriptors: np.ndarray,
    symbols: np.ndarray,
    folds: np.ndarray,
    config: DescriberConfig,
    fps: float,
    *,
    random_state: int,
    n_jobs: int,
    scheduler_address: str | None,
    bank_reuse: Mapping[str, Mapping[str, np.ndarray]] | None = None,
) -> Iterator[_HeldOutFold]:
    """Per fold (``folds``: each segment's), the recognisers fitted on the other folds; a fold
    with nothing to score is skipped."""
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
            [segment_features[int(i)] for i in train],
            descriptors[train],
            train_symbols,
            config,
            fps,
            random_state=random_state,
            n_jobs=n_jobs,
            scheduler_address=scheduler_address,
            progress=False,
            bank_reuse=bank_reuse,
            on_symbol=None,
        )
        yield _HeldOutFold(
            train, test, renumber, train_symbols, normaliser, bank, descriptor_model, rocket
        )


def _calibrated_temperature(
    segment_features: Sequence[np.ndarray],
    descriptors: np.ndarray,
    symbols: np.ndarray,
    groups: Sequence[str],
    config: DescriberConfig,
    fps: float,
    *,
    random_state: int,
    n_jobs: int,
    scheduler_address: str | None,
    bank_reuse: Mapping[str, Mapping[str, np.ndarray]] | None = None,
) -> float:
    """T for softmax(T * recognition scores), fitted on clip-grouped held-out folds.

    Each fold refits the recognisers on the other clips (same symbols) and scores its own
    segments; T maximises the held-out log-likelihood of their symbols. 1.0 when there are too
    few clips to hold any out.
    """
    folds = _grouped_folds(groups, config.calibration_folds, random_state)
    if folds is None:
        return 1.0
    held_scores: list[np.ndarray] = []
    truth: list[int] = []
    for fold in _held_out_folds(
        segment_features,
        descriptors,
        symbols,
        folds,
        config,
        fps,
        random_state=random_state,
        n_jobs=n_jobs,
        scheduler_address=scheduler_address,
        bank_reuse=bank_reuse,
    ):
        normaliser, bank, descriptor_model = fold.normaliser, fold.bank, fold.descriptor_model
        rocket = fold.rocket
        renumber, test = fold.renumber, fold.test
        for i in test.tolist():
            if int(symbols[i]) not in renumber:
                continue  # its symbol has no training segment in this fold
            features = segment_features[i]
            log_likelihoods = bank.score(_model_input(features, normaliser, config, fps))
            held_scores.append(
                _recognition_scores(
                    log_likelihoods, features, descriptor_model, config, fps, rocket
                )
            )
            truth.append(renumber[int(symbols[i])])
    if not truth:
        return 1.0
    upper = 10.0 if config.recognition == "fused" else 100.0
    temperature = fit_temperature(held_scores, truth, bounds=(1e-3, upper))
    log.info("probability temperature %.3g from %d held-out segments", temperature, len(truth))
    return temperature


def fit_describer(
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
    on_progress: Callable[[str, float], None] | None = None,
) -> Describer:
    """Train every module from segments and the sentences written for them.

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
    on_progress : called with (stage, fraction done): ``"fit HMMs"`` after each symbol,
        ``"language"`` at the start (0) and end (1) of the language modules
    """
    _check_config(config)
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
        bank_reuse=bank_reuse,
        on_symbol=symbol_done,
    )
    temperature = 1.0
    if config.sentences == "consensus" and config.calibration_folds:
        temperature = _calibrated_temperature(
            segment_features,
            descriptors,
            symbols,
            list(groups) if groups is not None else [str(i) for i in range(len(tokens))],
            config,
            fps,
            random_state=random_state,
            n_jobs=n_jobs,
            scheduler_address=scheduler_address,
            bank_reuse=bank_reuse,
        )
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
    calibration = None
    if config.sentences == "consensus" and config.probability_folds:
        calibration = _meaning_calibration(
            segment_features,
            descriptors,
            symbols,
            said,
            meaning_of,
            list(groups) if groups is not None else [str(i) for i in range(len(tokens))],
            config,
            fps,
            temperature=temperature,
            random_state=random_state,
            n_jobs=n_jobs,
            scheduler_address=scheduler_address,
            bank_reuse=bank_reuse,
        )
    language = MotionLanguageModel(
        min(config.n_latent, n_symbols), n_iter=config.latent_iter, random_state=random_state
    ).fit(counts)
    ngram = NGramModel(
        config.ngram_order, smoothing=config.smoothing, end_token=config.end_token
    ).fit([ids for sentences in encoded for ids in sentences], len(vocabulary))
    if on_progress is not None:
        on_progress("language", 1.0)
    return Describer(
        config,
        normaliser,
        bank,
        language,
        ngram,
        vocabulary,
        symbol_sentences,
        symbol_segments,
        fps=fps,
        descriptor_model=descriptor_model,
        rocket=rocket,
        temperature=temperature,
        phrases=phrases,
        subjects=subjects,
        calibration=calibration,
    )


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
    segment_features: Sequence[np.ndarray],
    descriptors: np.ndarray,
    symbols: np.ndarray,
    said: Sequence[Sequence[tuple[tuple[int, ...], tuple[int, ...]]]],
    meaning_of: Callable[[tuple[int, ...]], tuple[str, ...]],
    groups: Sequence[str],
    config: DescriberConfig,
    fps: float,
    *,
    temperature: float,
    random_state: int,
    n_jobs: int,
    scheduler_address: str | None,
    bank_reuse: Mapping[str, Mapping[str, np.ndarray]] | None = None,
) -> MeaningCalibration | None:
    """The meaning probabilities' calibration, fitted on group-held-out folds of the training set.

    Each fold refits the recognisers and the meaning table on the other groups (same symbols)
    and describes its own segments as ``Describer`` would. A shown meaning counts as right by
    label accuracy's rule with the learner's symbols for labels: the training sentences with
    that meaning come mostly from segments of the held-out segment's symbol. None with fewer
    than ``MIN_CALIBRATION_SEGMENTS`` segments, too few groups to hold any out, or no
    held-out segment with a symbol left to find.
    """
    if len(segment_features) < MIN_CALIBRATION_SEGMENTS:
        return None
    folds = _grouped_folds(groups, config.probability_folds, random_state)
    if folds is None:
        return None
    shown: list[ShownMeaning] = []
    correct: list[bool] = []
    for fold in _held_out_folds(
        segment_features,
        descriptors,
        symbols,
        folds,
        config,
        fps,
        random_state=random_state,
        n_jobs=n_jobs,
        scheduler_address=scheduler_address,
        bank_reuse=bank_reuse,
    ):
        normaliser, bank, descriptor_model = fold.normaliser, fold.bank, fold.descriptor_model
        rocket = fold.rocket
        renumber, train, test, train_symbols = fold.renumber, fold.train, fold.test, fold.symbols
        table = MeaningTable(
            phrase_tables(
                [said[int(i)] for i in train], train_symbols.tolist(), len(renumber), meaning_of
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
            features = segment_features[i]
            log_likelihoods = bank.score(_model_input(features, normaliser, config, fps))
            scores = _recognition_scores(
                log_likelihoods, features, descriptor_model, config, fps, rocket
            )
            posterior = softmax(scores, temperature)
            truth = str(renumber[int(symbols[i])])
            own = {meaning_of(rest) for _, rest in said[i]}
            ranked = table.rank(posterior, _CALIBRATION_K, config.n_mix_symbols)
            for key, _ in ranked:
                shown.append(ShownMeaning(table.evidence(key, posterior), float(posterior.max())))
                # Right if mostly said of the segment's symbol, or said of the segment itself:
                # two symbols may share a meaning ("walks" fast and slow), and a sentence
                # the crowd wrote for this very segment describes it whichever symbol owns it.
                correct.append(labels.label_of(key) == truth or key in own)
    if not correct:
        return None
    calibration = MeaningCalibration().fit(shown, correct)
    log.info(
        "meaning probabilities calibrated on %d shown sentences (%.0f%% right)",
        len(correct),
        100.0 * float(np.mean(correct)),
    )
    return calibration
