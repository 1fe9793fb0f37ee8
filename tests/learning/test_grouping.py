import numpy as np
import pytest

from app.learning.grouping import group_segments, split_by_words_and_motion, tfidf_vectors
from app.learning.phrasing import stems
from app.learning.text import tokenize


def tokens_of(*segments):
    return [[tokenize(s) for s in sentences] for sentences in segments]


def test_group_segments_pools_agreeing_sentences():
    segments = tokens_of(
        ["A person walks forward.", "He is walking forward."],
        ["Someone walks forward.", "A person walks forward slowly."],
        ["A person waves a hand.", "He waves goodbye."],
        ["Someone waves goodbye.", "A person waves."],
        ["A person bows politely."],
    )
    symbols = group_segments(segments, method="sentences", distance_threshold=0.7)
    assert symbols[0] == symbols[1]
    assert symbols[2] == symbols[3]
    assert len({symbols[0], symbols[2], symbols[4]}) == 3
    assert symbols.tolist()[0] == 0  # numbered in order of first appearance


def test_group_segments_per_segment_is_identity():
    segments = tokens_of(["a person walks"], ["a person walks"])
    np.testing.assert_array_equal(group_segments(segments, method="per-segment"), [0, 1])


def test_group_segments_rejects_unknown_method():
    with pytest.raises(ValueError, match="grouping must be one of"):
        group_segments(tokens_of(["a b c"]), method="kmeans")


def test_tfidf_vectors_ignore_words_every_segment_uses():
    vectors = tfidf_vectors(tokens_of(["a person walks"], ["a person runs"]))
    assert vectors.shape == (2, 4)
    np.testing.assert_allclose(np.linalg.norm(vectors, axis=1), 1.0)
    assert float(vectors[0] @ vectors[1]) == pytest.approx(0.0)


# --- words and motion ---------------------------------------------------------------------------


def words_of(*segments):
    return [[stems(tokenize(s)) for s in sentences] for sentences in segments]


def descriptors(rng, n, turn, n_dims=6):
    """n descriptor rows: column 0 is the turn, the rest noise shared by every motion."""
    rows = rng.normal(0.0, 1.0, size=(n, n_dims))
    rows[:, 0] = rng.normal(turn, 0.1, size=n)
    return rows


def test_words_motion_parts_left_and_right_when_the_motion_differs(rng):
    left = [["walks to the left", "turns to the left and walks"]] * 12
    right = [["walks to the right", "turns to the right and walks"]] * 12
    segment_words = words_of(*left, *right)
    motion = np.vstack([descriptors(rng, 12, 1.5), descriptors(rng, 12, -1.5)])
    symbols, _ = split_by_words_and_motion(segment_words, motion)
    assert len(set(symbols[:12])) == 1 and len(set(symbols[12:])) == 1
    assert symbols[0] != symbols[12]


def test_words_motion_keeps_one_symbol_when_words_disagree_but_motion_does_not(rng):
    # A crowd writing "left hand" or "right hand" at random for the same waves.
    sides = rng.permutation(["left"] * 12 + ["right"] * 12)
    segment_words = words_of(*[[f"waves with the {s} hand", "waves goodbye"] for s in sides])
    symbols, splits = split_by_words_and_motion(segment_words, descriptors(rng, 24, 0.0))
    assert len(set(symbols)) == 1 and splits == []


def test_words_motion_parts_left_and_right_by_words_within_one_group(rng):
    # Same sentences but for one word: they agglomerate, then the word split parts them.
    segment_words = words_of(
        *[["a slow walk towards the left side"]] * 10,
        *[["a slow walk towards the right side"]] * 10,
    )
    motion = np.vstack([descriptors(rng, 10, 1.0), descriptors(rng, 10, -1.0)])
    symbols, splits = split_by_words_and_motion(segment_words, motion, merge_alpha=1e-300)
    assert len(set(symbols)) == 2 and splits and splits[0].word in {"left", "right"}


def test_words_motion_keeps_different_words_apart_however_few(rng):
    segment_words = words_of(["bows politely"], ["bows"], ["waves goodbye"], ["waves a hand"])
    symbols, _ = split_by_words_and_motion(segment_words, descriptors(rng, 4, 0.0))
    assert symbols[0] == symbols[1] != symbols[2] == symbols[3]


def test_words_motion_merges_varied_phrasings_of_one_motion(rng):
    phrasings = ["walks forward", "walks slowly", "walks ahead calmly", "walks on", "walks"]
    segment_words = words_of(*[[p, "walks forward"] for p in phrasings * 3])
    symbols, _ = split_by_words_and_motion(segment_words, descriptors(rng, 15, 0.0))
    assert len(set(symbols)) == 1


@pytest.mark.slow
@pytest.mark.shared_data
def test_words_motion_parts_the_real_crowds_directions(shared_data):
    """Real clips, a real crowd: walking left, right, back and forward get symbols of their own
    (the crowd's sentences differ in one word there, and so does the motion)."""
    from collections import Counter

    from app.learning.phrasing import learn_subject_phrases, split_subject
    from app.motion.descriptors import segment_descriptor
    from app.motion.features import FeatureConfig
    from app.training.dataset import load_segment_features, read_pairs

    segments = read_pairs(shared_data / "crowd-kit" / "bandai-1-pairs.csv", split_column="split")
    train = [s for s in segments if s.split == "train"]
    features = load_segment_features(train, shared_data / "bandai-1", FeatureConfig())
    tokens = [[tokenize(t) for t in s.sentences] for s in train]
    subjects = learn_subject_phrases(t for sentences in tokens for t in sentences)
    words = [[stems(split_subject(t, subjects)[1]) for t in sentences] for sentences in tokens]
    descriptors = np.array([segment_descriptor(f, FeatureConfig().fps) for f in features])
    symbols, _ = split_by_words_and_motion(words, descriptors)
    for label in ("walk", "walk-left", "walk-right", "walk-back"):
        mine = [sym for sym, s in zip(symbols, train, strict=True) if s.label == label]
        symbol, count = Counter(mine).most_common(1)[0]
        members = [s.label for sym, s in zip(symbols, train, strict=True) if sym == symbol]
        assert count == len(mine), (label, Counter(mine))  # all of the label in one symbol
        # ... and none of another direction (a single segment of some action seen once may
        # join: one segment is no evidence that its motion differs).
        others = Counter(m for m in members if m != label)
        assert all(n == 1 for n in others.values()), (label, Counter(members))
        assert not others.keys() & {"walk", "walk-left", "walk-right", "walk-back"}, others


def test_moderated_tests_part_two_single_segments_whose_motions_differ_clearly(rng):
    # One kick and one run share a word ("forward"); plain t-tests have no power at one
    # segment a side, the moderated test judges them on how much one motion usually varies.
    background = [["waves goodbye"]] * 6 + [["bows politely"]] * 6
    segment_words = words_of(*background, ["kicks forward"], ["runs forward"], ["kicks ahead"])
    motion = np.vstack([descriptors(rng, 12, 0.0), descriptors(rng, 3, 0.0)])
    motion[12, 0], motion[13, 0], motion[14, 0] = 8.0, -8.0, 8.1  # far apart, in sds of 0.1-1
    plain, _ = split_by_words_and_motion(segment_words, motion)
    moderated, _ = split_by_words_and_motion(segment_words, motion, prior_df=4.0)
    assert plain[12] == plain[13]  # the plain test cannot part them
    assert moderated[12] != moderated[13]
    assert moderated[12] == moderated[14]  # a kick like the first still joins it
    assert len(set(moderated[:6])) == 1 and len(set(moderated[6:12])) == 1


def label_purity(symbols, labels) -> float:
    """Share of segments whose label is their symbol's most common one."""
    from collections import Counter

    by_symbol = Counter(zip(symbols.tolist(), labels, strict=True))
    majority: dict[int, int] = {}
    for (symbol, _), n in by_symbol.items():
        majority[symbol] = max(majority.get(symbol, 0), n)
    return sum(majority.values()) / len(labels)


@pytest.mark.slow
@pytest.mark.shared_data
def test_moderated_tests_give_a_small_real_crowd_purer_symbols(shared_data):
    """Real clips, a small real crowd (30 clips x 2 sentences, as bench_accuracy.py draws it):
    the moderated motion tests part motions the plain tests merge (kicks and dashes among the
    walks), so more of each symbol's segments share one action label."""
    import sys
    from pathlib import Path

    from app.learning.phrasing import FUNCTION_WORDS, learn_subject_phrases, split_subject, stem
    from app.motion.descriptors import DESCRIPTOR_RESOLUTION, segment_descriptor
    from app.motion.features import FeatureConfig
    from app.training.dataset import load_segment_features, read_pairs

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from bench_accuracy import small_crowd

    segments = read_pairs(shared_data / "crowd-kit" / "bandai-1-pairs.csv", split_column="split")
    trimmed, draws = small_crowd(segments)
    gains = []
    for train, _ in draws:
        crowd = [trimmed[i] for i in train]
        features = load_segment_features(crowd, shared_data / "bandai-1", FeatureConfig())
        tokens = [[tokenize(t) for t in s.sentences] for s in crowd]
        subjects = learn_subject_phrases(t for sentences in tokens for t in sentences)
        words = [[stems(split_subject(t, subjects)[1]) for t in ts] for ts in tokens]
        motion = np.array([segment_descriptor(f, FeatureConfig().fps) for f in features])

        plain, moderated = (
            split_by_words_and_motion(
                words,
                motion,
                prior_df=prior_df,
                resolution=np.array(DESCRIPTOR_RESOLUTION),
                function_words=frozenset(stem(w) for w in FUNCTION_WORDS),
            )[0]
            for prior_df in (0.0, 4.0)
        )
        labels = [s.label for s in crowd]
        gains.append(label_purity(moderated, labels) - label_purity(plain, labels))
    assert min(gains) >= 0.0 and float(np.mean(gains)) >= 0.05, gains
