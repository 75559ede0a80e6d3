"""Statistics of a LeRobot dataset, computed as LeRobot 0.6.1 computes them (docs/format.md,
"LeRobot datasets"), so that a policy normalised by `meta/stats.json` sees the columns it is fed.

Per episode and feature: min, max, mean, std (from the mean of squares, as LeRobot's running
statistics), count (frames), and the quantiles q01, q10, q50, q90, q99 read from a histogram of
5,000 bins over [min, max] with linear interpolation inside the bin.  Camera features: per
channel over a sample of the episode's frames (all of them up to 100 frames, then n**0.75),
every 2nd/3rd/... pixel of frames of 300 pixels a side or more, in 0..1, shaped (3, 1, 1), the
count being the frames sampled.  The dataset's statistics aggregate the episodes': min of mins,
max of maxes, count-weighted mean, the pooled variance, count-weighted mean of each quantile.

numpy only: the import and the export use it, and a test recomputes the export's numbers from
its written columns beside it.
"""
from __future__ import annotations

import numpy as np

QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
QUANTILE_KEYS = tuple(f"q{round(q * 100):02d}" for q in QUANTILES)
QUANTILE_BINS = 5000
STAT_KEYS = ("min", "max", "mean", "std", "count") + QUANTILE_KEYS
EDGE_PAD = 1e-10                       # LeRobot widens the histogram's range by this much each side
MIN_SAMPLES, MAX_SAMPLES, SAMPLE_POWER = 100, 10_000, 0.75
DOWNSAMPLE_FROM, DOWNSAMPLE_TO = 300, 150


def _histogram_quantile(col: np.ndarray, q: float) -> float:
    """The value below which a fraction q of col lies, from a histogram of QUANTILE_BINS bins."""
    edges = np.linspace(col.min() - EDGE_PAD, col.max() + EDGE_PAD, QUANTILE_BINS + 1)
    cumsum = np.cumsum(np.histogram(col, bins=edges)[0])
    target = q * len(col)
    k = int(np.searchsorted(cumsum, target))
    if k == 0:                       # LeRobot answers the lower edge for the first bin
        return float(edges[0])
    if k >= len(cumsum):
        return float(edges[-1])
    before, inside = cumsum[k - 1], cumsum[k] - cumsum[k - 1]
    if inside == 0:
        return float(edges[k])
    return float(edges[k] + (target - before) / inside * (edges[k + 1] - edges[k]))


def vector_stats(x: np.ndarray, count: int | None = None) -> dict[str, np.ndarray]:
    """Statistics of the rows of x ((n,) or (n, d)); one value per column, count = n rows."""
    rows = x.reshape(len(x), -1)
    # LeRobot promotes to at least float32 before squaring: int64 columns become float64
    rows = rows.astype(np.result_type(rows.dtype, np.float32), copy=False)
    n = len(rows)
    mean = rows.mean(0)
    stats = {"min": rows.min(0), "max": rows.max(0), "mean": mean,
             "count": np.array([n if count is None else count])}
    if n < 2:                        # too few rows for a histogram: LeRobot gives the mean
        stats["std"] = rows.std(0)
        stats.update({k: mean.copy() for k in QUANTILE_KEYS})
        return stats
    stats["std"] = np.sqrt(np.maximum(0, (rows ** 2).mean(0) - mean ** 2))
    for key, q in zip(QUANTILE_KEYS, QUANTILES):
        stats[key] = np.array([_histogram_quantile(rows[:, j], q) for j in range(rows.shape[1])])
    return stats


def sample_indices(n: int) -> np.ndarray:
    """The frames of an n-frame episode that enter its camera statistics."""
    low = min(MIN_SAMPLES, n)
    k = max(low, min(int(n ** SAMPLE_POWER), MAX_SAMPLES))
    return np.round(np.linspace(0, n - 1, k)).astype(int)


def image_stats(frames: np.ndarray) -> dict[str, np.ndarray]:
    """Per-channel statistics of (n, h, w, 3) uint8 frames in 0..1, each shaped (3, 1, 1)."""
    sample = frames[sample_indices(len(frames))]
    h, w = sample.shape[1:3]
    if max(h, w) >= DOWNSAMPLE_FROM:
        step = int(max(h, w) / DOWNSAMPLE_TO)
        sample = sample[:, ::step, ::step]
    stats = vector_stats(sample.reshape(-1, sample.shape[-1]), count=len(sample))
    return {k: v if k == "count" else (v / 255.0).reshape(-1, 1, 1) for k, v in stats.items()}


def aggregate(episodes: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """One feature's dataset statistics from its episodes' statistics."""
    counts = np.array([float(s["count"][0]) for s in episodes])
    total = counts.sum()
    shape = (-1,) + (1,) * np.ndim(episodes[0]["mean"])
    w = (counts / total).reshape(shape)
    means = np.stack([s["mean"] for s in episodes])
    mean = (means * w).sum(0)
    var = ((np.stack([s["std"] for s in episodes]) ** 2 + (means - mean) ** 2) * w).sum(0)
    out = {"min": np.stack([s["min"] for s in episodes]).min(0),
           "max": np.stack([s["max"] for s in episodes]).max(0),
           "mean": mean, "std": np.sqrt(var), "count": np.array([int(total)])}
    for key in QUANTILE_KEYS:
        out[key] = (np.stack([s[key] for s in episodes]) * w).sum(0)
    return out


def to_json(stats: dict[str, dict[str, np.ndarray]]) -> dict:
    return {feat: {k: np.asarray(v).tolist() for k, v in s.items()} for feat, s in stats.items()}
