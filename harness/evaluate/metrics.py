"""The paper's top-k protocol (Section 4.1.1), as pure functions.

Per seed: the success rate is the mean of the k highest evaluation success rates over training, k
as the suite's YAML gives it (`top_k`: 5 on MetaWorld and Adroit, as on DexArt; elsewhere 1, the
single highest). Across seeds: mean and (population)
standard deviation. Table 1's Average: the mean of the benchmark-group means ± their sample
standard deviation (ddof = 1), which recomputes the paper's 75.5 ± 18.6 for H3DP from its
per-task table.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def top_k_kind(k: int, evaluations: int) -> str:
    """What `top_k_success` computes from this many evaluations: "one" (the single evaluation),
    "all" (k or fewer: the mean of them all, not a top-k) or "top" (the mean of the k highest)."""
    if evaluations == 1:
        return "one"
    return "all" if evaluations <= k else "top"


def top_k_phrase(k: int, evaluations: int) -> str:
    """`top_k_kind` in the console's words."""
    return {"one": "1 evaluation", "all": f"mean of {evaluations} evaluations",
            "top": f"top-{k}" if k > 1 else "best"}[top_k_kind(k, evaluations)]


def top_k_success(evaluations: Sequence[float], k: int) -> float:
    """Mean of the k highest values; with fewer than k evaluations, the mean of all of them."""
    if k < 1:
        raise ValueError(f"k must be at least 1, got {k}")
    if len(evaluations) == 0:
        raise ValueError("no evaluations")
    ordered = np.sort(np.asarray(evaluations, dtype=np.float64))[::-1]
    return float(ordered[:k].mean())


def across_seeds(per_seed: Sequence[float]) -> tuple[float, float]:
    """(mean, std) over seeds; std is 0 for a single seed (numpy's ddof=0, as DP3's scripts report)."""
    values = np.asarray(per_seed, dtype=np.float64)
    if values.size == 0:
        raise ValueError("no seeds")
    return float(values.mean()), float(values.std())


def paper_average(group_means: Sequence[float]) -> tuple[float, float]:
    """Table 1's Average over benchmark groups: (mean of the group means, their sample std with
    ddof = 1; NaN for a single group, which has no spread)."""
    values = np.asarray(group_means, dtype=np.float64)
    if values.size == 0:
        raise ValueError("no groups")
    return float(values.mean()), float(values.std(ddof=1)) if values.size > 1 else float("nan")
