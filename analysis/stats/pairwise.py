"""Pairwise Wilcoxon signed-rank tests between the conditions of one factor, Holm-corrected."""

from __future__ import annotations

import itertools

import numpy as np

from analysis.stats.holm import holm
from analysis.stats.signed_rank import batch_p, rank_biserial
from analysis.stats.wide import to_wide

COLUMNS = ["a", "b", "n", "w_plus", "p", "p_holm", "rank_biserial", "method"]


def pairs(k: int) -> list[tuple[int, int]]:
    """Index pairs (i, j), i < j, in condition order: the family Holm corrects over."""
    return list(itertools.combinations(range(k), 2))


def pairwise_wide(x: np.ndarray, conditions: list[str], method: str = "auto") -> list[dict]:
    """One row per pair of columns of a subjects x conditions matrix; W+ is of a minus b."""
    idx = pairs(len(conditions))
    if not idx:
        return []
    d = np.stack([x[:, i] - x[:, j] for i, j in idx])
    sr, p, labels = batch_p(d, method)
    p_holm = holm(p)
    r = rank_biserial(sr.w2, sr.n)
    return [{"a": conditions[i], "b": conditions[j], "n": int(sr.n[m]), "w_plus": float(sr.w2[m]) / 2.0,
             "p": float(p[m]), "p_holm": float(p_holm[m]), "rank_biserial": float(r[m]), "method": str(labels[m])}
            for m, (i, j) in enumerate(idx)]


def pairwise_wilcoxon(df, dv: str = "rating", within: str = "condition", subject: str = "participant_id", *,
                      method: str = "auto", order: list[str] | None = None):
    """Rows a, b, n (non-zero differences), w_plus (R's V of a - b), p, p_holm, rank_biserial, method.

    method: 'auto' (exact, or the exact permutation distribution with ties/zeros, normal beyond
    ENUMERATION_LIMIT differences), 'exact'/'permutation' (always enumerate), 'normal' (normal
    approximation with continuity correction) or 'r' (R's wilcox.test(paired=TRUE) defaults).
    """
    import pandas as pd

    wide = to_wide(df, dv, within, subject, order)
    return pd.DataFrame(pairwise_wide(wide.values, wide.conditions, method), columns=COLUMNS)
