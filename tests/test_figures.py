"""Every figure of the reports passes the layout check of heli_sym.reports.figures (labels with
units, nothing outside the canvas, no overlapping texts, legends clear of the data), the check
itself fails on a bad figure, and the claims table's verdicts follow the measured numbers.

The report's figures are drawn from the quick plan run in-process once per session (the
``paper_quick`` fixture of conftest.py, which tests/test_paper.py shares; about 20 s on two cores,
its learning test included), not read back from PNG files: the check needs the matplotlib
artists."""

import copy
import re

import pytest

matplotlib = pytest.importorskip("matplotlib")
matplotlib.use("Agg")
import matplotlib.pyplot as plt

from heli_sym.reports import paper
from heli_sym.reports.figures import layout_problems

REPORT_PNGS = {"fig2_q1", "fig3_q2", "fig4_e1", "fig5_e2", "fig4_e1_zoom", "fig5_e2_zoom", "fig6_tau1", "fig7_tau2",
               "fig8_dq3", "convergence", "approximation", "global", "gain_study", "reuse", "weight_sign",
               "dl_spectrum", "dl_convergence", "dl_approximation", "dl_reuse"}


@pytest.fixture
def quick(paper_quick):
    """(runs, claims, analysis) of the quick plan (14 s horizons, two gains)."""
    return paper_quick


def _check(fig, dimensionless=()):
    try:
        return layout_problems(fig, dimensionless)
    finally:
        plt.close(fig)


def test_every_report_figure_passes_the_layout_check(quick):
    runs, claims, _ = quick
    problems, names = {}, set()
    for name, fig in paper.figure_list(runs, claims):
        names.add(name.removesuffix(".png"))
        p = _check(fig, paper.DIMENSIONLESS)
        if p:
            problems[name] = p
    assert names == REPORT_PNGS
    assert not problems, problems


def test_analysis_figures_pass_the_layout_check(P, pvec):
    from heli_sym.model.analysis import analyze
    from heli_sym.reports import analysis

    res = analyze(P, pvec)
    for name, fig in (("pole_zero", analysis.pole_zero_figure(res["lin"])),
                      ("zero_dynamics", analysis.phase_portrait_figure(res))):
        assert _check(fig) == [], name


def _good_figure():
    fig, ax = plt.subplots(figsize=(6, 3.5), layout="constrained")
    ax.plot([0, 1, 2], [0, 1, 4], label="q1")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("q1 (m)")
    ax.legend(loc="lower left", bbox_to_anchor=(0, 1.01), frameon=False)
    return fig


def test_the_layout_check_fails_on_a_bad_figure():
    assert _check(_good_figure()) == []
    # a figure with every defect the check looks for
    fig, axs = plt.subplots(1, 2, figsize=(6, 3))
    fig.subplots_adjust(wspace=0.0)  # the right panel's y tick labels run into the left panel
    x = [0, 0.5, 1, 1.5, 2]
    axs[0].plot(x, [1.0] * 5, label="level")      # a flat line through the upper right corner
    axs[0].plot(x, [0.0] * 5, label="zero")
    axs[0].legend(loc="upper right")              # ... under the legend
    axs[0].legend_.set_bbox_to_anchor((1.0, 1.05), transform=axs[0].transAxes)
    axs[0].set_ylabel("speed")                    # no unit
    axs[0].set_title("a title far too long for the canvas of this small figure, it runs over the edge " * 2)
    axs[1].plot(x, [1e5 * v for v in x], label="e1")
    axs[1].set_xlabel("t (s)")                    # axs[1] has no y label, axs[0] no x label
    leg1 = axs[1].legend(loc="upper left")
    axs[1].add_artist(leg1)
    axs[1].legend(["again"], loc="upper left")    # a second legend on top of the first
    p = "\n".join(_check(fig))
    for frag in ("no y label", "no x label", "'speed' names no unit", "runs outside the figure canvas",
                 "the legend covers data", "legend overlaps", "runs into axes 0"):
        assert frag in p, (frag, p)
    # a dimensionless label passes when listed
    fig = _good_figure()
    fig.axes[0].set_ylabel("v1")
    assert "names no unit" in "\n".join(_check(fig))
    fig = _good_figure()
    fig.axes[0].set_ylabel("v1")
    assert _check(fig, ("v1",)) == []


def test_ratios_read_as_factors():
    assert paper.ratio_text(45.0, 1.0) == "45x worse"
    assert paper.ratio_text(1.0, 620.0) == "620x better"
    assert paper.ratio_text(1.0, 0.0016 ** -1) == "620x better"
    assert paper.ratio_text(1.7, 1.0) == "1.7x worse"
    assert paper.ratio_text(1.03, 1.0) == "equal (within 5 %)"
    assert paper.ratio_text(39000.0, 1.0) == "39,000x worse"
    assert paper.ratio_text(float("nan"), 1.0) == "n/a"


def _verdict(c, n):
    return next(v["verdict"] for v in paper.claim_verdicts(c) if v["claim"] == n)


def test_verdicts_follow_the_numbers(quick):
    _, claims, _ = quick
    vs = paper.claim_verdicts(claims)
    assert [v["claim"] for v in vs] == list(range(1, 12))
    assert all(v["verdict"] in paper.VERDICTS and "\n" not in v["reason"] for v in vs)
    assert claims["verdicts"] == vs
    c = copy.deepcopy(claims)
    # claim 9: the learned controller against the adaptive one, decided by the s clean numbers
    for traj in ("same", "similar"):
        for s in ("s1_clean", "s2_clean"):
            c["reuse"][traj][s]["learned"] = c["reuse"][traj][s]["adaptive"] / 10
    assert _verdict(c, 9) == "holds"
    for traj in ("same", "similar"):
        for s in ("s1_clean", "s2_clean"):
            c["reuse"][traj][s]["learned"] = c["reuse"][traj][s]["adaptive"] * 45
    assert _verdict(c, 9) == "does not hold"
    assert "45x worse" in next(v["reason"] for v in paper.claim_verdicts(c) if v["claim"] == 9)
    c["reuse"]["same"]["s1_clean"]["learned"] = c["reuse"]["same"]["s1_clean"]["adaptive"] / 10
    assert _verdict(c, 9) == "partly"
    c["reuse"]["same"]["s1_clean"]["learned"] = None  # a missing run (claims.json writes NaN as null)
    assert _verdict(c, 9) == "not testable"
    # claim 4: better than both model-based controllers, or worse than both
    c["model_based"]["nominal"] = {k: v * 1e6 for k, v in claims["model_based"]["nominal"].items()}
    c["model_based"]["error_0.2"] = {k: v * 1e6 for k, v in claims["model_based"]["error_0.2"].items()}
    assert _verdict(c, 4) == "holds"
    c["model_based"]["nominal"] = {k: v * 1e-6 for k, v in claims["model_based"]["nominal"].items()}
    c["model_based"]["error_0.2"] = {k: v * 1e-6 for k, v in claims["model_based"]["error_0.2"].items()}
    assert _verdict(c, 4) == "does not hold"
    # claim 10 and claim 7
    c["printed"]["weight_sign"]["status"] = "ok"
    assert _verdict(c, 10) == "holds"
    c["printed"]["weight_sign"]["status"] = "diverged"
    assert _verdict(c, 10) == "does not hold"
    c["convergence"]["period_change"] = None  # the quick plan is too short for two periods of q2d
    assert _verdict(c, 7) == "not testable"
    c["convergence"]["period_change"] = [0.03, 0.02]
    assert _verdict(c, 7) == "partly"
    c["convergence"]["period_change"] = [0.03, 0.5]
    assert _verdict(c, 7) == "does not hold"


def test_report_table_has_one_word_verdicts_and_captions(quick):
    runs, claims, ana = quick
    text = paper.report(runs, claims, ana)
    table = text.split("## Claims of the paper against what was measured", 1)[1].split("## Claim details", 1)[0]
    rows = [r for r in table.splitlines() if re.match(r"\| \d+ \|", r)]
    assert len(rows) == 11
    for r in rows:
        cells = [x.strip() for x in r.strip("|").split("|")]
        assert len(cells) == 4, r
        assert cells[2].strip("*") in paper.VERDICTS, r
        n = cells[0]
        assert f"(#claim-{n})" in cells[3] and f"\n### Claim {n}\n" in text
    assert not re.search(r"\b0\.\d+x\b", text), "a ratio below 1 written as a factor"
    assert not re.search(r"(better|worse|equal) \(\d", text), "the old 'better (0.0016x)' form"
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("!["):
            assert lines[i + 1] == "" and lines[i + 2].startswith("*") and lines[i + 2].endswith("*"), line


def test_dl_claims_have_the_documented_fields_and_verdicts_follow_the_numbers(quick):
    """claims.json's "dl" block (docs/learning.md): the fields of each variant, and each verdict
    flips with the numbers it is decided from."""
    from heli_sym.reports import learning as R

    runs, claims, _ = quick
    dl = claims["dl"]
    assert set(dl["verdict"]) == {"convergence", "approximation", "reuse"}
    assert all(v in paper.VERDICTS for v in dl["verdict"].values())
    b = dl["variants"]["designed"]
    for key in ("periods", "t_learn", "pe", "epsilon_star", "approximation", "approximation_over_epsilon_star",
                "output_change_last_period", "reuse"):
        assert key in b, key
    assert set(b["pe"]["n1"]) >= {"directions_above_1e-3", "eig_ratio_5"}
    assert set(b["reuse"]) == {"adaptive", "learned", "feedback", "warm"}
    for r in b["reuse"].values():
        assert set(r) >= {"e1_rms_by_period", "e2_rms_by_period", "settle_s", "effort", "states", "wall_s"}
    assert b["reuse"]["adaptive"]["states"] == 7 + sum(b["pe"][n]["nodes"] for n in ("n1", "n2"))
    assert b["reuse"]["learned"]["states"] == 7
    plan = R.QUICK_PLAN
    # convergence: decided by the last period's output change
    r2 = copy.deepcopy(runs)
    conv = r2["dl/designed/learn"]["convergence"]
    for n in ("n1", "n2"):
        conv[n]["output_change"][-1] = 1e-4
    assert R.dl_claims(r2, plan)["verdict"]["convergence"] == "holds"
    conv["n2"]["output_change"][-1] = 0.5
    assert R.dl_claims(r2, plan)["verdict"]["convergence"] == "partly"
    # approximation: within 10 eps*
    d = r2["dl/designed/learn"]["diagnostics"]
    for n in ("n1", "n2"):
        d[n]["approximation_over_epsilon_star"] = 2.0
    assert R.dl_claims(r2, plan)["verdict"]["approximation"] == "holds"
    d["n1"]["approximation_over_epsilon_star"] = 50.0
    assert R.dl_claims(r2, plan)["verdict"]["approximation"] == "partly"
    # reuse: the learned controller's first period below adaptation from zero and the feedback alone
    cell = R.cell_name("designed", "same", 1.0, 1.0, "learned")
    for e in ("e1", "e2"):
        r2[cell][f"{e}_rms_by_period"][0] = 1e-3 * min(r2[R.cell_name("designed", "same", 1.0, 1.0, c)][f"{e}_rms_by_period"][0]
                                                     for c in ("adaptive", "feedback"))
    assert R.dl_claims(r2, plan)["verdict"]["reuse"] == "holds"
    r2[cell]["e2_rms_by_period"][0] *= 1e6
    assert R.dl_claims(r2, plan)["verdict"]["reuse"] == "does not hold"
    # a stable learned controller beats adaptation from zero that diverged (if it beats the feedback alone)
    r2[cell]["e2_rms_by_period"][0] /= 1e6
    r2[R.cell_name("designed", "same", 1.0, 1.0, "adaptive")]["status"] = "diverged"
    assert R.dl_claims(r2, plan)["verdict"]["reuse"] == "holds"
    r2[cell]["status"] = "diverged"
    assert R.dl_claims(r2, plan)["verdict"]["reuse"] == "does not hold"
    r2[cell]["status"] = "ok"
    r2[cell]["e2_rms_by_period"][0] = float("nan")
    assert R.dl_claims(r2, plan)["verdict"]["reuse"] == "not testable"
    # a NaN output change (one learning period) is not testable, not a failure
    conv["n1"]["output_change"][-1] = conv["n2"]["output_change"][-1] = float("nan")
    assert R.dl_claims(r2, plan)["verdict"]["convergence"] == "not testable"
