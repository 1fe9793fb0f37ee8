import numpy as np
import pytest

from app.learning.describer import PRESETS, Describer, fit_describer
from app.motion.features import extract_features
from app.motion.synthetic import DEMO_SENTENCES, make_motion

ACTIONS = ("walk", "wave", "squat")


@pytest.fixture(scope="module")
def training_set():
    rng = np.random.default_rng(7)
    features, sentences, labels = [], [], []
    for action in ACTIONS:
        for _ in range(4):
            features.append(extract_features(make_motion(action, rng=rng, duration_s=3.0)))
            sentences.append(list(DEMO_SENTENCES[action][:2]))
            labels.append(action)
    return features, sentences, labels


@pytest.fixture(scope="module", params=["paper", "default"])
def describer(request, training_set):
    features, sentences, _ = training_set
    config = PRESETS[request.param].replace(n_states=5, n_iter=5)
    return fit_describer(features, sentences, config, random_state=0)


def test_fit_describer_pools_agreeing_segments(training_set):
    features, sentences, _ = training_set
    fitted = fit_describer(features, sentences, PRESETS["default"].replace(n_states=5, n_iter=5))
    assert fitted.n_symbols == len(ACTIONS)
    paper = fit_describer(features, sentences, PRESETS["paper"].replace(n_states=5, n_iter=5))
    assert paper.n_symbols == len(features)


def test_describe_returns_k_distinct_ranked_sentences(describer):
    rng = np.random.default_rng(99)
    query = extract_features(make_motion("wave", rng=rng, duration_s=3.0))
    description = describer.describe(query, k=4)
    texts = [t for t, _ in description.sentences]
    assert len(texts) == len(set(texts)) == 4
    scores = [s for _, s in description.sentences]
    assert scores == sorted(scores, reverse=True)
    lls = [ll for _, ll in description.symbols]
    assert lls == sorted(lls, reverse=True)


def test_describe_default_names_the_new_motion(training_set):
    features, sentences, _ = training_set
    fitted = fit_describer(features, sentences, PRESETS["default"].replace(n_states=5, n_iter=5))
    rng = np.random.default_rng(123)
    for action in ACTIONS:
        query = extract_features(make_motion(action, rng=rng, duration_s=3.0))
        top = fitted.describe(query, k=1).sentences[0][0]
        references = {" ".join(s.lower().rstrip(".").split()) for s in DEMO_SENTENCES[action][:2]}
        assert top in references, (action, top)


def test_describer_round_trips_arrays(describer, training_set):
    arrays, meta = describer.to_arrays()
    loaded = Describer.from_arrays(arrays, meta)
    query = training_set[0][5]
    assert loaded.describe(query, k=3) == describer.describe(query, k=3)


def test_describe_rejects_bad_k(describer, training_set):
    with pytest.raises(ValueError, match="k must be at least 1"):
        describer.describe(training_set[0][0], k=0)


def test_fit_describer_rejects_mismatched_inputs(training_set):
    features, sentences, _ = training_set
    with pytest.raises(ValueError, match="12 segments but 11 sentence lists"):
        fit_describer(features, sentences[:-1], PRESETS["default"])
    with pytest.raises(ValueError, match="no sentence with a word"):
        fit_describer(features[:2], [["..."], ["a person walks"]], PRESETS["default"])
