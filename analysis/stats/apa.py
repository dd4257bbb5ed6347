"""Result sentences in APA style (7th ed.): statistics to two decimals, p to three without the
leading zero, 'p < .001' below that; used by the report beside the tables."""

from __future__ import annotations

import math


def p_text(p: float | None) -> str:
    """'p = .009', 'p < .001', 'p = 1.00'... the APA way."""
    if p is None or (isinstance(p, float) and math.isnan(p)):
        return "p not available"
    if p < 0.001:
        return "p < .001"
    if p >= 0.9995:
        return "p = 1.00"
    return f"p = {p:.3f}".replace("0.", ".", 1)


def _num(x: float | None, digits: int = 2) -> str:
    return "n/a" if x is None else f"{x:.{digits}f}"


def _friedman(factor: str, fr: dict, alpha: float) -> str:
    p_exact = fr.get("p_exact")
    decisive = p_exact if p_exact is not None else fr.get("p")
    verdict = "a significant" if decisive is not None and decisive < alpha else "no significant"
    exact = ""
    if p_exact is not None:
        how = "exact" if fr.get("method") == "exact" else f"Monte-Carlo, {fr.get('resamples')} resamples"
        exact = f" ({how} {p_text(p_exact)})"
    return (f"For {factor}, a Friedman test showed {verdict} difference between conditions, "
            f"χ²({fr['df']}, N = {fr['n']}) = {_num(fr['chi2'])}, {p_text(fr['p'])}{exact}, "
            f"W = {_num(fr['kendall_w'])}.")


def _pair(row: dict) -> str:
    return (f"{row['a']} vs {row['b']}: V = {row['w_plus']:g}, n = {row['n']}, {p_text(row['p'])}, "
            f"Holm-adjusted {p_text(row['p_holm'])}, r = {_num(row['rank_biserial'])} ({row['method']})")


def _anova(an: dict) -> str:
    text = (f"A repeated-measures ANOVA (sensitivity analysis) gave F({an['df1']}, {an['df2']}) = "
            f"{_num(an['F'])}, {p_text(an['p'])}, ηp² = {_num(an.get('np2'))}")
    if an.get("eps_gg") is not None and an["df1"] > 1:
        text += f"; with the Greenhouse-Geisser correction (ε = {_num(an['eps_gg'])}), {p_text(an['p_gg'])}"
    return text + "."


def apa(summary_for_factor: dict, alpha: float = 0.05) -> list[str]:
    """The sentences for one factor of `summarize(...)['by_factor']`."""
    s = summary_for_factor
    out: list[str] = []
    if s.get("friedman"):
        out.append(_friedman(s["factor"], s["friedman"], alpha))
    if s.get("pairwise"):
        out.append("Pairwise Wilcoxon signed-rank tests with Holm's correction: "
                   + "; ".join(_pair(r) for r in s["pairwise"]) + ".")
    if s.get("rm_anova"):
        out.append(_anova(s["rm_anova"]))
    out.extend(s.get("notes", []))
    return out
