import numpy as np
import pytest

from app.demo.synthetic import DEMO_SENTENCES, make_motion
from app.learning.describer import Describer
from app.learning.describer_config import PRESETS
from app.learning.phrasing import FUNCTION_WORDS, meaning_key, split_subject, stem
from app.motion.features import extract_features
from tests.utils import written_with_subject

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
    return Describer(config, random_state=0).fit(features, sentences)


def test_describer_fit_pools_agreeing_segments(training_set):
    features, sentences, _ = training_set
    fitted = Describer(PRESETS["default"].replace(n_states=5, n_iter=5)).fit(features, sentences)
    assert fitted.n_symbols == len(ACTIONS)
    paper = Describer(PRESETS["paper"].replace(n_states=5, n_iter=5)).fit(features, sentences)
    assert paper.n_symbols == len(features)


def test_describe_returns_k_distinct_sentences_with_probabilities(describer):
    rng = np.random.default_rng(99)
    query = extract_features(make_motion("wave", rng=rng, duration_s=3.0))
    description = describer.describe(query, k=4)
    texts = [t for t, _ in description.sentences]
    assert len(texts) == len(set(texts)) == 4
    assert all(0.0 <= p <= 1.0 for _, p in description.sentences)
    weights = description.weights
    assert weights == sorted(weights, reverse=True)
    assert sum(weights) == pytest.approx(1.0, abs=1e-6), (describer.config.name, sum(weights))


def test_describe_default_gives_one_sentence_per_meaning_and_the_asked_subject(training_set):
    features, sentences, _ = training_set
    fitted = Describer(PRESETS["default"].replace(n_states=5, n_iter=5)).fit(features, sentences)
    query = extract_features(make_motion("walk", rng=np.random.default_rng(5), duration_s=3.0))
    plain = fitted.describe(query, k=3)
    rests = [" ".join(t.split()[2:]) if t.startswith("a person") else t for t, _ in plain.sentences]
    assert len(set(rests)) == len(rests)  # "a person walks" and "he walks" are one candidate
    asked = fitted.describe(query, k=3, subject="She")
    assert all(written_with_subject(text, "she") for text, _ in asked.sentences)
    assert asked.sentences[0][0].startswith("she ")
    assert [p for _, p in asked.sentences] == [p for _, p in plain.sentences]
    # 12 segments: too few for a calibration, so the figure is the evidence itself. The first
    # sentence is said for every segment of the most probable symbol: that symbol's posterior.
    assert fitted.calibration is None
    assert plain.sentences[0][1] == pytest.approx(plain.weights[0])


def test_not_sure_when_the_top_is_unlikely_or_another_motion_is_as_likely(training_set):
    features, sentences, _ = training_set
    fitted = Describer(PRESETS["default"].replace(n_states=5, n_iter=5)).fit(features, sentences)
    walk, wave = DEMO_SENTENCES["walk"][0], DEMO_SENTENCES["wave"][0]
    walk_symbol = fitted.meanings.strongest_owner(fitted.meaning(walk), np.ones(3))
    wave_symbol = fitted.meanings.strongest_owner(fitted.meaning(wave), np.ones(3))
    posterior = np.zeros(fitted.n_symbols)
    posterior[walk_symbol], posterior[wave_symbol] = 0.55, 0.45
    margin = fitted.config.contradiction_margin
    posterior = fitted._symbol_evidence(posterior)
    assert fitted._not_sure([(walk, 0.45)], posterior)  # more likely wrong than right
    assert not fitted._not_sure([(walk, 0.8)], posterior)
    # The next sentence is another symbol's (another motion) and nearly as likely: not sure.
    assert fitted._not_sure([(walk, 0.55), (wave, 0.55 - margin / 2)], posterior)
    assert not fitted._not_sure([(walk, 0.55), (wave, 0.55 - 2 * margin)], posterior)
    # A second wording of the same motion is no contradiction.
    other_walk = DEMO_SENTENCES["walk"][1]
    assert not fitted._not_sure([(walk, 0.55), (other_walk, 0.55)], posterior)


def test_describe_default_names_the_new_motion(training_set):
    features, sentences, _ = training_set
    fitted = Describer(PRESETS["default"].replace(n_states=5, n_iter=5)).fit(features, sentences)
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
    # The default's within-symbol neighbours travel with the model (the presets that generate
    # sentences by search have none).
    has_neighbours = describer.config.name == "default"
    assert (loaded.neighbours is not None) == has_neighbours
    assert any(name.startswith("neighbours.") for name in arrays) == has_neighbours


def test_a_describer_with_the_minirocket_expert_ranks_three_experts_and_round_trips(
    training_set,
):
    features, sentences, labels = training_set
    config = PRESETS["default"].replace(n_states=5, n_iter=5, rocket_expert=True)
    fitted = Describer(config, random_state=0).fit(features, sentences)
    assert fitted.rocket is not None and fitted.rocket.n_symbols_ == fitted.n_symbols
    query = extract_features(make_motion("squat", rng=np.random.default_rng(3), duration_s=3.0))
    top = fitted.describe(query, k=3).sentences[0][0]
    assert "squat" in top, top
    arrays, meta = fitted.to_arrays()
    assert any(name.startswith("rocket.") for name in arrays)
    loaded = Describer.from_arrays(arrays, meta)
    assert loaded.describe(query, k=3) == fitted.describe(query, k=3)
    # Without the option no expert is fitted or saved.
    plain = Describer(config.replace(rocket_expert=False)).fit(features, sentences)
    assert plain.rocket is None and not any(n.startswith("rocket.") for n in plain.to_arrays()[0])


def test_describe_rejects_bad_k(describer, training_set):
    with pytest.raises(ValueError, match="k must be at least 1"):
        describer.describe(training_set[0][0], k=0)


def test_describer_fit_rejects_mismatched_inputs(training_set):
    features, sentences, _ = training_set
    with pytest.raises(ValueError, match="12 segments but 11 sentence lists"):
        Describer(PRESETS["default"]).fit(features, sentences[:-1])
    with pytest.raises(ValueError, match="no sentence with a word"):
        Describer(PRESETS["default"]).fit(features[:2], [["..."], ["a person walks"]])


def test_describer_fit_can_fit_the_temperature_on_held_out_clips(training_set):
    features, sentences, _ = training_set
    config = PRESETS["default"].replace(n_states=5, n_iter=5, calibration_folds=3)
    groups = [f"clip-{i}" for i in range(len(features))]
    fitted = Describer(config).fit(features, sentences, groups=groups)
    plain = Describer(config.replace(calibration_folds=0)).fit(features, sentences)
    assert plain.temperature == 1.0
    assert 1e-3 <= fitted.temperature <= 10.0 and fitted.temperature != 1.0
    query = features[0]
    assert fitted.describe(query).weights != plain.describe(query).weights


def test_generated_sentences_fill_k_without_splices_or_repeated_meanings(training_set):
    features, sentences, _ = training_set
    fitted = Describer(PRESETS["default"].replace(n_states=5, n_iter=5)).fit(features, sentences)
    query = extract_features(make_motion("squat", rng=np.random.default_rng(8), duration_s=3.0))
    # More sentences than the crowd wrote meanings for: the search fills the rest.
    many = fitted.describe(query, k=12).sentences
    keys = []
    for text, _ in many:
        _, rest = split_subject(text.split(), fitted.subjects)
        keys.append(meaning_key(rest))
        content = [stem(w) for w in text.split() if w not in FUNCTION_WORDS]
        assert len(set(content)) == len(content), f"a splice: {text!r}"
    assert len(set(keys)) == len(keys)
