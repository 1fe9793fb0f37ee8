"""Segment boundary suggestions from the motion itself.

A researcher marking segments wants cut points where one movement ends and the next begins. Two
cues, both computed on the per-frame features (:func:`~app.motion.features.extract_features`)
after standardising each dim over the clip (z-scores; constant dims are dropped):

1. **Velocity minima.** The whole-body speed ``v[t] = ||dz/dt|| / sqrt(d)`` (central differences,
   standardised units per second), smoothed by a Gaussian of ``smooth_s``. People pause, or at
   least slow down, between movements, and the turning points inside one (the bottom of a squat)
   are slow too. A local minimum counts when it is deep: its depth below the *lower* of the two
   highest speeds within ``window_s`` either side is at least ``min_depth`` of that speed
   (``1 - v[t] / min(max_left, max_right) >= min_depth``), so the small ripples of a steady walk
   are ignored.
2. **Change points.** For every frame ``t`` the windows ``[t - w, t)`` and ``[t, t + w)``
   (``w = window_s``) are summarised by per-dim means and variances, and compared by the
   symmetric Kullback-Leibler divergence of the two diagonal Gaussians, averaged over dims::

       J_d(t) = 1/2 [ vL/vR + vR/vL - 2 + (mL - mR)^2 (1/vL + 1/vR) ]

   (variances floored at ``var_floor`` in z units, so a still pose does not blow the ratio up).
   This is the two-window likelihood-ratio idea of change-point detection; a window near a gait
   cycle long sees a steady walk as stationary, while walk -> squat changes both mean posture
   and variance. Peaks of ``J`` above ``change_threshold`` (and above ``change_fraction`` of the
   clip's highest peak) are change points, each moved to the nearest local speed minimum within
   ``snap_s`` if there is one (the natural place to cut is where the body is slowest).

All candidates are ranked (change points first, by score; then minima, by depth) and kept
greedily when at least ``min_gap_s`` from every kept one and from both ends of the clip. Cost is
O(n d): window sums come from cumulative sums. No model is fitted, so the result does not
depend on a random seed; a left-to-right HMM's Viterbi state changes would be the heavier
alternative.
"""

from __future__ import annotations

import logging
import math

import numpy as np
from numpy.typing import NDArray

log = logging.getLogger(__name__)

METHOD = "velocity-minima+two-window-divergence"
# Dims whose standard deviation over the clip is below this are constant (no information).
_STD_EPS = 1e-9
# Window lengths of the change score, as multiples of ``window_s``.
_WINDOW_FACTORS = (0.5, 1.0, 1.5)


def _check(features: NDArray[np.float64], fps: float, **positive: float) -> NDArray[np.float64]:
    x = np.asarray(features, dtype=np.float64)
    if x.ndim != 2:
        raise ValueError(f"features must have shape (n_frames, n_dims), got {x.shape}")
    if not np.isfinite(x).all():
        row, col = np.argwhere(~np.isfinite(x))[0]
        raise ValueError(f"features must be finite, got {x[row, col]} at [{row}, {col}]")
    if not (math.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be a positive number (got {fps!r})")
    for name, value in positive.items():
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a number >= 0 (got {value!r})")
    return x


def _standardise(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """z-scores per dim over the clip; constant dims are dropped. Shape (n, d') with d' <= d."""
    std = x.std(axis=0)
    keep = std > _STD_EPS * max(1.0, float(np.abs(x).max(initial=0.0)))
    if not keep.any():
        return np.zeros((x.shape[0], 0))
    # Dims that hardly move (a little jitter) are not blown up to the size of the real movement:
    # each is scaled by at least the typical dim's spread.
    scale = np.maximum(std[keep], float(np.median(std[keep])))
    z: NDArray[np.float64] = (x[:, keep] - x[:, keep].mean(axis=0)) / scale
    return z


def _gaussian_smooth(values: NDArray[np.float64], sigma: float) -> NDArray[np.float64]:
    """1-D Gaussian low-pass of ``sigma`` samples with reflected ends. Shape as ``values``."""
    if sigma <= 0 or values.size < 2:
        return values.copy()
    radius = max(1, int(math.ceil(3 * sigma)))
    taps = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    taps /= taps.sum()
    padded = np.pad(values, radius, mode="reflect" if values.size > radius else "edge")
    return np.convolve(padded, taps, mode="valid")


def body_speed(
    features: NDArray[np.float64], fps: float, *, smooth_s: float = 0.1
) -> NDArray[np.float64]:
    """Smoothed whole-body speed of standardised features.

    Parameters
    ----------
    features : array, shape (n_frames, n_dims)
    fps : float
        Rate of the feature rows.
    smooth_s : float
        Standard deviation (s) of the Gaussian applied to the speed.

    Returns
    -------
    array, shape (n_frames,)
        ``||dz/dt|| / sqrt(d)`` in standard deviations per second (0 for fewer than 2 frames).
    """
    x = _check(features, fps, smooth_s=smooth_s)
    z = _standardise(x)
    if z.shape[0] < 2 or z.shape[1] == 0:
        return np.zeros(x.shape[0])
    speed = np.linalg.norm(np.gradient(z, axis=0), axis=1) * fps / math.sqrt(z.shape[1])
    return _gaussian_smooth(speed, smooth_s * fps)


def _two_window_divergence(z: NDArray[np.float64], w: int, var_floor: float) -> NDArray[np.float64]:
    """``J(t)`` for windows of ``w`` rows, NaN where a window would leave the clip. Shape (n,)."""
    n, d = z.shape
    score = np.full(n, np.nan)
    if n < 2 * w:
        return score
    # Window sums from cumulative sums: S[k] = sum of rows < k.
    s1 = np.vstack([np.zeros((1, d)), np.cumsum(z, axis=0)])
    s2 = np.vstack([np.zeros((1, d)), np.cumsum(z * z, axis=0)])
    t = np.arange(w, n - w + 1)
    t = t[t < n]
    mean_l = (s1[t] - s1[t - w]) / w
    mean_r = (s1[t + w] - s1[t]) / w
    var_l = np.maximum((s2[t] - s2[t - w]) / w - mean_l**2, var_floor)
    var_r = np.maximum((s2[t + w] - s2[t]) / w - mean_r**2, var_floor)
    diff2 = (mean_l - mean_r) ** 2
    j = 0.5 * (var_l / var_r + var_r / var_l - 2.0 + diff2 * (1.0 / var_l + 1.0 / var_r))
    score[t] = j.mean(axis=1)
    return score


def change_score(
    features: NDArray[np.float64], fps: float, *, window_s: float = 0.8, var_floor: float = 0.05
) -> NDArray[np.float64]:
    """Two-window symmetric KL divergence between the motion before and after each frame.

    Computed for windows of ``window_s / 2``, ``window_s`` and ``1.5 window_s`` and reduced by
    the minimum over those that fit: a real change shows at every scale, while a periodic motion
    (a gait cycle) whose period does not divide the window fakes a difference of means only at
    some scales.

    Parameters
    ----------
    features : array, shape (n_frames, n_dims)
    fps : float
    window_s : float
        Middle length (s) of each of the two windows.
    var_floor : float
        Lower bound of each window's per-dim variance, in z units (squared std. deviations).

    Returns
    -------
    array, shape (n_frames,)
        ``J(t)`` averaged over dims (module docstring); 0 where not even the shortest windows
        fit in the clip.
    """
    x = _check(features, fps, window_s=window_s, var_floor=var_floor)
    z = _standardise(x)
    n = x.shape[0]
    if z.shape[1] == 0:
        return np.zeros(n)
    widths = [max(2, int(round(f * window_s * fps))) for f in _WINDOW_FACTORS]
    scores = np.vstack([_two_window_divergence(z, w, var_floor) for w in widths])
    valid = ~np.isnan(scores)
    reduced = np.where(valid, scores, np.inf).min(axis=0)
    # Near the ends only the shorter windows fit; the shortest alone is too easily fooled, so
    # the score needs the middle one.
    return np.where(valid[1], reduced, 0.0)


def _local_extrema(values: NDArray[np.float64], *, maxima: bool) -> NDArray[np.intp]:
    """Interior indices of local maxima (or minima); a flat run counts once, at its middle."""
    v = values if maxima else -values
    n = v.size
    found = []
    i = 1
    while i < n - 1:
        if v[i] > v[i - 1]:
            j = i
            while j + 1 < n and v[j + 1] == v[i]:
                j += 1
            if j + 1 < n and v[j + 1] < v[i]:
                found.append((i + j) // 2)
            i = j + 1
        else:
            i += 1
    return np.asarray(found, dtype=np.intp)


def suggest_boundaries(
    features: NDArray[np.float64],
    fps: float,
    *,
    min_gap_s: float = 0.3,
    smooth_s: float = 0.1,
    window_s: float = 0.8,
    min_depth: float = 0.5,
    change_threshold: float = 2.5,
    change_fraction: float = 0.25,
    snap_s: float = 0.25,
    var_floor: float = 0.05,
) -> list[float]:
    """Times (s) where a segment boundary is likely: deep velocity minima and change points.

    Parameters
    ----------
    features : array, shape (n_frames, n_dims)
        Per-frame features; row ``k`` describes time ``k / fps``.
    fps : float
        Rate of the feature rows (``FeatureConfig.fps``, not necessarily the clip's).
    min_gap_s : float
        No two suggestions closer than this, and none closer than this to either end.
    smooth_s, window_s, min_depth, change_threshold, change_fraction, snap_s, var_floor : float
        See the module docstring.

    Returns
    -------
    list of float
        Increasing times in seconds, multiples of ``1 / fps``; empty for a clip too short or
        too uniform to suggest anything.

    Raises
    ------
    ValueError
        If ``features`` is not a finite 2-D array or a parameter is out of range.
    """
    x = _check(
        features,
        fps,
        min_gap_s=min_gap_s,
        smooth_s=smooth_s,
        window_s=window_s,
        min_depth=min_depth,
        change_threshold=change_threshold,
        change_fraction=change_fraction,
        snap_s=snap_s,
    )
    n = x.shape[0]
    if n < 3:
        return []
    speed = body_speed(x, fps, smooth_s=smooth_s)
    score = change_score(x, fps, window_s=window_s, var_floor=var_floor)

    # (priority, frame): change points rank above minima, each family by its own strength.
    candidates: list[tuple[float, int]] = []
    peaks = _local_extrema(score, maxima=True)
    minima = _local_extrema(speed, maxima=False)
    if peaks.size:
        top = float(score[peaks].max())
        snap = snap_s * fps
        for p in peaks:
            if score[p] < change_threshold or score[p] < change_fraction * top:
                continue
            near = minima[np.abs(minima - p) <= snap]
            frame = int(near[np.argmin(np.abs(near - p))]) if near.size else int(p)
            candidates.append((1.0 + float(score[p]) / top, frame))
    w = max(1, int(round(window_s * fps)))
    for m in minima:
        left = speed[max(0, m - w) : m].max()
        right = speed[m + 1 : m + w + 1].max()
        shoulder = min(float(left), float(right))
        if shoulder <= 0:
            continue
        depth = 1.0 - float(speed[m]) / shoulder
        if depth >= min_depth:
            candidates.append((depth, int(m)))

    gap = min_gap_s * fps
    kept: list[int] = []
    for _priority, frame in sorted(candidates, key=lambda c: (-c[0], c[1])):
        if frame < gap or frame > (n - 1) - gap:
            continue
        if all(abs(frame - k) >= max(gap, 1.0) for k in kept):
            kept.append(frame)
    log.debug(
        "boundaries: %d frames at %g fps, %d candidates, %d kept",
        n,
        fps,
        len(candidates),
        len(kept),
    )
    return [k / fps for k in sorted(kept)]
