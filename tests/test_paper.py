"""The reproduction pipeline end to end, on the quick plan (14 s horizons): `heli-sym paper
--quick` in-process, its runs those of the session's ``paper_quick`` (conftest.py; the figure
checks of tests/test_figures.py draw from the same), so that the plan runs once per session."""

import copy
import json

from heli_sym import cli
from heli_sym.reports import paper


def test_paper_quick_writes_report_claims_and_figures(tmp_path, paper_quick, monkeypatch, capsys):
    asked = []

    def collect(workers=2, progress=True, quick=False, config="default", backend="c"):
        asked.append((quick, config, backend))
        return copy.deepcopy(paper_quick)

    monkeypatch.setattr(paper, "collect", collect)
    assert cli.main(["paper", "--quick", "--out", str(tmp_path), "--quiet"]) == 0, capsys.readouterr().err[-2000:]
    assert asked == [(True, "default", "c")]
    c = json.loads((tmp_path / "claims.json").read_text())
    for traj in ("same", "similar"):
        for e in ("e1_rms", "e2_rms"):
            assert set(c["reuse"][traj][e]) >= {"adaptive", "learned"}
            assert all(isinstance(v, float) for v in c["reuse"][traj][e].values())
    assert set(c["approximation"]) >= {"f1_rel_rms", "f2_rel_rms"}
    assert [g["k"] for g in c["gain_study"]] == [1.0, 0.01]
    for g in c["gain_study"]:
        assert set(g) >= {"k", "e1_rms_adaptive", "e1_rms_learned", "e2_rms_adaptive", "e2_rms_learned"}
    # the printed weight-law sign does what the Lyapunov argument predicts: it is not the stable law
    assert c["printed"]["weight_sign"]["status"] in ("ok", "diverged")
    report = (tmp_path / "REPORT.md").read_text()
    assert "Claims of the paper against what was measured" in report
    # one verdict per claim, one word from the fixed vocabulary, decided from the numbers (tests/test_figures.py)
    assert [v["claim"] for v in c["verdicts"]] == list(range(1, 12))
    assert {v["verdict"] for v in c["verdicts"]} <= {"holds", "does not hold", "partly", "not testable"}
    assert "| # | claim (paper) | verdict | reason |" in report and "## Claim details" in report
    for png in ("fig2_q1", "fig3_q2", "fig4_e1", "fig5_e2", "fig6_tau1", "fig7_tau2", "fig8_dq3", "convergence",
                "approximation", "global", "gain_study", "reuse", "weight_sign"):
        assert (tmp_path / f"{png}.png").read_bytes()[:4] == b"\x89PNG", png
        assert f"{png}.png" in report
    assert (tmp_path / "knowledge.h5").exists()
    # deterministic learning as the theory states it (docs/learning.md): the quick plan's variant
    dl = c["dl"]
    assert set(dl["variants"]) == {"designed"} and "Deterministic learning, tested as the theory states it" in report
    assert set(dl["variants"]["designed"]["reuse"]) == {"adaptive", "learned", "feedback", "warm"}
    for png in ("dl_spectrum", "dl_convergence", "dl_approximation", "dl_reuse"):
        assert (tmp_path / f"{png}.png").read_bytes()[:4] == b"\x89PNG", png
    # the coverage diagnostic (docs/controller.md#lattices): the default ranges cover the orbit;
    # the printed q3' range [-100, -50] rad/s misses the rotor speed (-124.7 rad/s) all the time
    cov = c["coverage"]
    assert min(min(cov["default"][z].values()) for z in ("z1", "z2")) > 0.99
    assert cov["printed"]["z1"]["q3'"] == 0.0 and cov["printed"]["z2"]["q3'"] == 0.0
    assert "Coverage of the lattice ranges" in report
    # the far starts also run without the robust term (is it the robust term that keeps them bounded?)
    assert all(v["no_robust_status"] in ("ok", "diverged") for v in c["global_stability"].values())
    # the sampled controller's lowest stable rate per gain, bisected around lambda / 2: the loop is
    # stable at the rate found and not at the one below it, and the limit falls with the gain
    sr = c["sample_rate"]
    assert set(sr) == {"1", "0.1", "0.01"} and "The sample rate the controller needs" in report
    for r in sr.values():
        assert 0 < r["unstable_hz"] < r["stable_hz"] <= 1.1 * r["unstable_hz"] * 1.0000001
    assert sr["1"]["stable_hz"] > sr["0.1"]["stable_hz"] > sr["0.01"]["stable_hz"]
    # controllers are compared by s clean (the e RMS holds the initial error's decay)
    tr = c["tracking"]
    assert 0 < tr["e1_floor"] <= tr["e1_rms"] and tr["s1_clean"] > 0
