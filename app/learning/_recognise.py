"""What the recognisers see of a segment and how their scores combine: shared by describing
(`describer.Describer`) and by the held-out folds of fitting (`_describer_fit`)."""

from __future__ import annotations

import numpy as np

from app.learning.describer_config import DescriberConfig
from app.learning.normalise import DiscriminantProjection, PoseNormaliser
from app.learning.recognition import DescriptorModel, RocketExpert, rank_fusion
from app.motion.descriptors import segment_descriptor, with_trajectory


def model_input(
    features: np.ndarray,
    normaliser: PoseNormaliser | DiscriminantProjection,
    config: DescriberConfig,
    fps: float,
) -> np.ndarray:
    """What the HMMs see: the features (with the trajectory) through the front end."""
    if config.trajectory:
        features = with_trajectory(features, fps)
    return normaliser.transform(features)


def recognition_scores(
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
