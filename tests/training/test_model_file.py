import json
import zipfile

import numpy as np
import pytest

from app.errors import ModelFileError
from app.training.model_file import FORMAT_VERSION, load_model, save_model


def sample_arrays():
    return {
        "means": np.arange(12.0).reshape(3, 4),
        "ids": np.array([3, 1, 2], dtype=np.int64),
        "order": np.array(3),
        "smoothing": np.array("kneser_ney"),
    }


def test_save_model_round_trips(tmp_path):
    path = save_model(tmp_path / "m.msm", sample_arrays(), {"config": "default", "n": 3})
    arrays, meta = load_model(path)
    assert meta == {"config": "default", "n": 3}
    np.testing.assert_array_equal(arrays["means"], sample_arrays()["means"])
    assert arrays["ids"].dtype == np.int64
    assert arrays["order"].shape == () and int(arrays["order"]) == 3
    assert str(arrays["smoothing"]) == "kneser_ney"
    assert not list(tmp_path.glob(".*tmp")), "temporary file left behind"


def test_load_model_refuses_missing_file(tmp_path):
    with pytest.raises(ModelFileError, match="no such model file"):
        load_model(tmp_path / "absent.msm")


def test_load_model_refuses_foreign_file(tmp_path):
    (tmp_path / "x.msm").write_bytes(b"BVH HIERARCHY not a model")
    with pytest.raises(ModelFileError, match="not a MotionScribe model file"):
        load_model(tmp_path / "x.msm")
    np.savez(tmp_path / "plain.npz", a=np.zeros(2))
    with pytest.raises(ModelFileError, match="no manifest.json"):
        load_model(tmp_path / "plain.npz")


def test_load_model_refuses_corrupt_array(tmp_path):
    path = save_model(tmp_path / "m.msm", sample_arrays(), {})
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    raw = bytearray(members["means.npy"])
    raw[-1] ^= 0xFF  # flip bits in the last float
    members["means.npy"] = bytes(raw)
    with zipfile.ZipFile(path, "w") as z:
        for n, data in members.items():
            z.writestr(n, data)
    with pytest.raises(ModelFileError, match="checksum mismatch in array 'means'"):
        load_model(path)


def test_load_model_refuses_truncated_file(tmp_path):
    path = save_model(tmp_path / "m.msm", sample_arrays(), {})
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(ModelFileError):
        load_model(path)


def test_load_model_refuses_newer_version(tmp_path):
    path = save_model(tmp_path / "m.msm", sample_arrays(), {})
    with zipfile.ZipFile(path) as z:
        members = {n: z.read(n) for n in z.namelist()}
    manifest = json.loads(members["manifest.json"])
    manifest["version"] = 99
    members["manifest.json"] = json.dumps(manifest).encode()
    with zipfile.ZipFile(path, "w") as z:
        for n, data in members.items():
            z.writestr(n, data)
    with pytest.raises(ModelFileError, match="version 99 is not supported"):
        load_model(path)


def test_load_model_refuses_pickled_array(tmp_path):
    path = tmp_path / "evil.msm"
    with zipfile.ZipFile(path, "w") as z:
        manifest = {
            "format": "motionscribe-model",
            "version": FORMAT_VERSION,
            "meta": {},
            "arrays": {"x": {"sha256": "0"}},
        }
        z.writestr("manifest.json", json.dumps(manifest))
        import io

        buffer = io.BytesIO()
        np.save(buffer, np.array([{"a": 1}], dtype=object), allow_pickle=True)
        z.writestr("x.npy", buffer.getvalue())
    with pytest.raises(ModelFileError, match="corrupt"):
        load_model(path)


def test_save_model_rejects_object_arrays(tmp_path):
    with pytest.raises(ValueError, match="dtype object"):
        save_model(tmp_path / "m.msm", {"x": np.array([None])}, {})
    assert not list(tmp_path.iterdir())


def test_trained_model_with_another_feature_layout_is_refused(tmp_path, monkeypatch):
    """An old model must be refused with a message, not fail later on a feature count."""
    from app.demo.synthetic import DEMO_SENTENCES, make_motion
    from app.learning.describer_config import PRESETS
    from app.motion import features as features_module
    from app.motion.features import FeatureConfig, extract_features
    from app.training import trained_model
    from app.training.dataset import PairsSegment

    rng = np.random.default_rng(2)
    segments, feats = [], []
    for action in ("walk", "wave", "squat"):
        for i in range(3):
            feats.append(extract_features(make_motion(action, rng=rng, duration_s=2.0)))
            segments.append(
                PairsSegment(f"{action}{i}.bvh", None, None, list(DEMO_SENTENCES[action][:2]))
            )
    config = PRESETS["default"].replace(n_states=3, n_iter=2)
    model = trained_model.train_model(segments, feats, config, FeatureConfig())
    path = trained_model.save_trained_model(tmp_path / "m.msm", model)
    assert trained_model.load_trained_model(path).describer.n_symbols == model.describer.n_symbols
    # The same file read by a MotionScribe whose features mean something else.
    monkeypatch.setattr(features_module, "FEATURE_SEMANTICS_VERSION", 99)
    with pytest.raises(ModelFileError, match="laid out differently.*train the model again"):
        trained_model.load_trained_model(path)


def test_large_arrays_are_memory_mapped_read_only_and_aligned(tmp_path):
    """Every process serving a model shares its large arrays through the page cache."""
    import mmap

    from app.training.model_file import MAP_FROM_BYTES

    big = np.random.default_rng(0).normal(size=(MAP_FROM_BYTES // 8 + 5, 3))
    arrays = {**sample_arrays(), "big": big, "big32": big.astype(np.float32)}
    path = save_model(tmp_path / "m.msm", arrays, {})
    loaded, _ = load_model(path)
    for name in ("big", "big32"):
        np.testing.assert_array_equal(loaded[name], arrays[name])
        assert isinstance(loaded[name].base, np.memmap), f"{name} was copied, not mapped"
        assert not loaded[name].flags.writeable
        assert loaded[name].ctypes.data % 64 == 0, "array bytes not 64-byte aligned"
    assert not isinstance(loaded["means"].base, mmap.mmap | np.memmap)  # small: read
    copied, _ = load_model(path, mmap=False)
    assert copied["big"].flags.writeable and not isinstance(copied["big"].base, np.memmap)
    # Any ZIP reader (numpy's own npz loader included) still reads the padded members.
    with np.load(path, allow_pickle=False) as plain:
        np.testing.assert_array_equal(plain["big"], big)


def test_corrupt_mapped_array_is_refused(tmp_path):
    from app.training.model_file import MAP_FROM_BYTES

    big = np.arange(MAP_FROM_BYTES // 8 * 2, dtype=np.float64)
    path = save_model(tmp_path / "m.msm", {"big": big}, {})
    data = bytearray(path.read_bytes())
    at = data.index(big[1000:1002].tobytes())
    data[at] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match="checksum mismatch in array 'big'"):
        load_model(path)


def test_version_2_compressed_files_are_still_read(tmp_path):
    """Files written before memory-mapping (deflated members, version 2) load into memory."""
    import hashlib
    import io

    big = np.arange(300_000, dtype=np.float64)
    manifest = {
        "format": "motionscribe-model",
        "version": 2,
        "meta": {"n": 1},
        "arrays": {
            "big": {
                "dtype": "float64",
                "shape": [300_000],
                "sha256": hashlib.sha256(big.tobytes()).hexdigest(),
            }
        },
    }
    path = tmp_path / "old.msm"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("manifest.json", json.dumps(manifest))
        buffer = io.BytesIO()
        np.save(buffer, big)
        z.writestr("big.npy", buffer.getvalue())
    arrays, meta = load_model(path)
    np.testing.assert_array_equal(arrays["big"], big)
    assert meta == {"n": 1}
