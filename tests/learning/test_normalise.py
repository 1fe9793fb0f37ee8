import numpy as np

from app.learning.normalise import PoseNormaliser


def test_pose_normaliser_whitens(rng):
    mixing = rng.normal(size=(6, 6))
    sequences = [rng.normal(size=(50, 6)) @ mixing + rng.normal(size=6) * 5 for _ in range(4)]
    normaliser = PoseNormaliser(remove_sequence_mean=True, n_components=3).fit(sequences)
    out = np.concatenate([normaliser.transform(s) for s in sequences])
    assert out.shape == (200, 3)
    np.testing.assert_allclose(np.cov(out, rowvar=False), np.eye(3), atol=1e-8)


def test_pose_normaliser_removes_each_sequence_mean(rng):
    base = rng.normal(size=(40, 4))
    normaliser = PoseNormaliser(remove_sequence_mean=True, n_components=None).fit([base])
    shifted = normaliser.transform(base + 100.0)
    np.testing.assert_allclose(shifted, normaliser.transform(base), atol=1e-9)


def test_pose_normaliser_round_trips_arrays(rng):
    sequences = [rng.normal(size=(30, 5))]
    fitted = PoseNormaliser(False, 2).fit(sequences)
    loaded = PoseNormaliser.from_arrays(
        fitted.to_arrays(), remove_sequence_mean=False, n_components=2
    )
    np.testing.assert_allclose(loaded.transform(sequences[0]), fitted.transform(sequences[0]))
