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
    *,
    descriptor: np.ndarray | None = None,
) -> np.ndarray:
    """One score per symbol (higher = more likely) from the configured experts.

    Symbols whose log-likelihood is -inf (left out by the bank's prefilter) score -inf: the
    experts rank the shortlisted symbols among themselves. ``descriptor``: the motion's
    segment descriptor when the caller has it already (computed from ``features`` if not).
    """
    per_frame: np.ndarray = log_likelihoods / max(len(features), 1)
    if config.recognition == "hmm" or descriptor_model is None:
        return per_frame
    if descriptor is None:
        descriptor = segment_descriptor(features, fps)
    descriptor_scores = descriptor_model.score(descriptor)
    more = [rocket.score(features)] if rocket is not None and config.recognition == "fused" else []
    scored = np.isfinite(log_likelihoods)
    if scored.all() and config.recognition == "descriptor":
        return descriptor_scores
    if scored.all():
        return rank_fusion(per_frame, descriptor_scores, *more)
    scores = np.full(len(log_likelihoods), -np.inf)
    if config.recognition == "descriptor":
        scores[scored] = descriptor_scores[scored]
    else:
        scores[scored] = rank_fusion(
            per_frame[scored], descriptor_scores[scored], *(m[scored] for m in more)
        )
    return scores
