"""Findings: the t distribution, paired differences and the verdicts of claims, on hand-made runs."""

import json
import math
import re
from pathlib import Path

import pytest
import yaml

from helpers import REPO, run_cli, write_run
from lara.analysis.findings import (
    Claim,
    findings_markdown,
    judge_sweep,
    load_claims,
    parse_claim,
)
from lara.analysis.report import write_findings, write_report
from lara.analysis.runs import load_runs
from lara.analysis.stats import (
    holm_adjusted,
    incomplete_beta,
    paired_t,
    t_cdf,
    t_quantile,
    t_two_sided_p,
    tost_p,
)

# ---- the t distribution ---------------------------------------------------------------------


@pytest.mark.parametrize("p, df, table", [(0.975, 1, 12.7062), (0.975, 2, 4.3027), (0.975, 4, 2.7764),
                                          (0.95, 10, 1.8125), (0.975, 10, 2.2281), (0.995, 30, 2.7500)])
def test_t_quantiles_are_the_table_values(p, df, table):
    assert t_quantile(p, df) == pytest.approx(table, abs=1e-4)
    assert t_quantile(1 - p, df) == pytest.approx(-table, abs=1e-4)


def test_t_cdf_matches_its_closed_forms():
    # df = 1 is the Cauchy distribution, df = 2 has a closed form too.
    for t in (-3.0, -0.5, 0.0, 1.0, 7.0):
        assert t_cdf(t, 1) == pytest.approx(0.5 + math.atan(t) / math.pi, abs=1e-12)
        assert t_cdf(t, 2) == pytest.approx(0.5 + t / (2 * math.sqrt(2 + t * t)), abs=1e-12)
    assert t_cdf(math.inf, 3) == 1.0 and t_cdf(-math.inf, 3) == 0.0


def test_two_sided_p_of_the_table_quantile_is_alpha():
    assert t_two_sided_p(12.7062, 1) == pytest.approx(0.05, abs=1e-5)
    assert t_two_sided_p(2.2281, 10) == pytest.approx(0.05, abs=1e-4)
    assert t_two_sided_p(-2.2281, 10) == t_two_sided_p(2.2281, 10)
    assert t_two_sided_p(0.0, 5) == 1.0 and t_two_sided_p(math.inf, 5) == 0.0


def test_incomplete_beta_knows_its_special_cases():
    assert incomplete_beta(1, 1, 0.3) == pytest.approx(0.3)  # uniform
    assert incomplete_beta(2.5, 2.5, 0.5) == pytest.approx(0.5)  # symmetric
    assert incomplete_beta(2, 3, 0.4) == pytest.approx(1 - incomplete_beta(3, 2, 0.6))
    with pytest.raises(ValueError, match="0 <= x <= 1"):
        incomplete_beta(1, 1, 1.5)


def test_paired_t_on_differences_1_2_3():
    test = paired_t([1.0, 2.0, 3.0])
    assert (test.n, test.mean, test.sd) == (3, 2.0, 1.0)
    low, high = test.interval(0.95)
    half = 4.302653 * 1.0 / math.sqrt(3)  # t_{0.975, 2} sd / sqrt(n)
    assert low == pytest.approx(2 - half, abs=1e-6) and high == pytest.approx(2 + half, abs=1e-6)
    t = 2.0 / (1.0 / math.sqrt(3))
    assert test.p == pytest.approx(1 - t / math.sqrt(2 + t * t), abs=1e-12)  # df = 2: P(|T| >= t)
    with pytest.raises(ValueError, match="2 or more"):
        paired_t([1.0])


def test_holm_multiplies_the_smallest_p_by_the_family_size_and_keeps_the_order():
    # sorted 0.01, 0.03, 0.04 of m = 3: 0.03, 0.06, max(0.06, 0.04); a claim without a test is left out
    adjusted = holm_adjusted([0.01, 0.04, 0.03, None])
    assert adjusted[:3] == pytest.approx([0.03, 0.06, 0.06]) and adjusted[3] is None
    assert holm_adjusted([0.6, 0.7]) == pytest.approx([1.0, 1.0])  # capped at 1
    assert holm_adjusted([]) == [] and holm_adjusted([None]) == [None]


def test_identical_differences_have_no_spread():
    assert paired_t([1.5, 1.5]).p == 0.0 and paired_t([1.5, 1.5]).interval() == (1.5, 1.5)
    assert paired_t([0.0, 0.0, 0.0]).p == 1.0


def test_tost_is_below_alpha_exactly_when_the_90_percent_interval_is_inside_the_margin():
    test = paired_t([0.5, 1.0, 0.0, 0.7])
    low, high = test.interval(0.90)
    for margin in (0.5, 1.0, high + 1e-6, high - 1e-6, 3.0):
        assert (tost_p(test, margin) < 0.05) == (-margin < low and high < margin), margin
    # The larger one-sided p: here that of H0 mean >= +margin.
    se, margin = test.se, 2.0
    assert tost_p(test, margin) == pytest.approx(t_cdf((test.mean - margin) / se, 3))


# ---- claims ---------------------------------------------------------------------------------

def test_claims_are_parsed_and_malformed_ones_named():
    assert parse_claim({"above": ["rays", "fourier"]}, "f") == Claim("above", ("rays", "fourier"))
    assert parse_claim({"rising": "latents.N"}, "f") == Claim("rising", key="latents.N")
    assert parse_claim({"equivalent": [512, 128], "margin": 2}, "f") == Claim("equivalent", ("512", "128"), margin=2.0)
    for bad in ({"above": ["rays"]}, {"equivalent": ["a", "b"]}, {"equivalent": ["a", "b"], "margin": -1},
                {"above": ["a", "a"]}, {"rising": ["x"]}, {"below": ["a", "b"]}, "rays > fourier",
                {"above": ["a", "b"], "rising": "N"}):
        with pytest.raises(ValueError, match=r"f: .* is not a finding: write \{above"):
            parse_claim(bad, "f")


def test_every_findings_file_names_rows_of_its_sweep_grid():
    """Like sweeps/wandb/, sweeps/findings/ is kept in step with the Hydra grids. A row outside
    the grid is one the sweep file's header runs into the same dir (`input_emb=plucker,petr,...`)."""
    sweeps = REPO / "sweeps"
    files = sorted((sweeps / "findings").glob("*.yaml"))
    assert {p.stem for p in files} >= {
        "input_embeddings", "input_embeddings_cpu", "input_embeddings_geometry_free_cpu", "query_embeddings",
        "query_embeddings_cpu", "query_embeddings_geometry_free_cpu", "sensitivity_N", "sensitivity_N_cpu",
        "sensitivity_M", "sensitivity_M_cpu", "sensitivity_L", "sensitivity_L_cpu", "settings_visibility",
        "settings_visibility_cpu"}
    for path in files:
        grid = yaml.safe_load((sweeps / path.name).read_text())["hydra"]["sweeper"]["params"]
        swept = {k: [v.strip() for v in str(vals).split(",")] for k, vals in grid.items()
                 if k != "seed" and "," in str(vals)}
        (key, values), = swept.items()
        claims = load_claims(path.stem, sweeps)
        assert claims.claims, path.name
        assert claims.reference is None or claims.reference in values, path.name
        text = (sweeps / path.name).read_text()
        header_rows = {v for m in re.finditer(rf"{re.escape(key)}=([\w,]+)", text) for v in m.group(1).split(",")}
        for claim in claims.claims:
            assert set(claim.rows) <= set(values) | header_rows and claim.key in (None, key), (path.name, claim)
        assert f"sweeps/findings/{path.name}" in (sweeps / path.name).read_text(), "the sweep file names its claims"


# ---- verdicts on hand-made sweeps -----------------------------------------------------------

def sweep_files(sweeps: Path, name: str, grid: str, findings: str) -> None:
    """sweeps/<name>.yaml with `grid` as its sweeper params and sweeps/findings/<name>.yaml."""
    (sweeps / "findings").mkdir(parents=True, exist_ok=True)
    (sweeps / f"{name}.yaml").write_text(f"hydra:\n  sweeper:\n    params:\n{grid}")
    (sweeps / "findings" / f"{name}.yaml").write_text(findings)


def ious(root: Path, key: str, table: dict[str, list[float]], name: str = "emb") -> None:
    """One run per (value, seed): table = {value: [IoU in % of seed 0, seed 1, ...]}."""
    for value, per_seed in table.items():
        for seed, iou in enumerate(per_seed):
            write_run(root, [f"{key}={value}", f"seed={seed}"], iou / 100, sweep_name=name)


def verdicts_of(root: Path, sweeps: Path, name: str = "emb") -> dict:
    findings = judge_sweep(load_runs(root), name, sweeps, metric="best.val/iou")
    return {v.label: v for v in findings.verdicts}


@pytest.fixture
def sweeps(tmp_path):
    return tmp_path / "sweeps"


def test_a_known_paired_difference_gives_its_mean_and_interval(tmp_path, sweeps):
    sweep_files(sweeps, "emb", "      input_emb: rays,fourier\n      seed: 0,1,2\n",
                "findings:\n  - above: [rays, fourier]\n")
    ious(tmp_path / "emb", "input_emb", {"rays": [31, 22, 43], "fourier": [30, 20, 40]})  # differences 1, 2, 3
    v = verdicts_of(tmp_path / "emb", sweeps)["rays above fourier"]
    test = v.comparison.test
    assert v.comparison.seeds == ("0", "1", "2") and test.mean == pytest.approx(2.0)
    half = 4.302653 / math.sqrt(3)
    assert test.interval(0.95) == pytest.approx((2 - half, 2 + half), abs=1e-5)
    assert v.verdict == "undecided" and v.reason == "not significant (p ≥ 0.05)" and v.p == pytest.approx(0.0742, abs=1e-4)
    assert v.paper == "+4.9 (35.4 vs 30.5)"


def test_a_consistent_gain_is_reproduced_and_its_opposite_reversed(tmp_path, sweeps):
    sweep_files(sweeps, "emb", "      input_emb: rays,fourier\n      seed: 0,1,2\n",
                "findings:\n  - above: [rays, fourier]\n  - above: [fourier, rays]\n")
    ious(tmp_path / "emb", "input_emb", {"rays": [35, 25, 45], "fourier": [30, 20.5, 39.5]})  # 5, 4.5, 5.5
    verdicts = verdicts_of(tmp_path / "emb", sweeps)
    assert verdicts["rays above fourier"].verdict == "reproduced" and verdicts["rays above fourier"].p < 0.01
    reversed_ = verdicts["fourier above rays"]
    assert reversed_.verdict == "reversed" and reversed_.comparison.test.mean == pytest.approx(-5.0)
    # two claims with one p: Holm doubles both (the smaller p times 2, the next one at least that)
    p = reversed_.p
    assert verdicts["rays above fourier"].p == pytest.approx(p)
    assert [v.p_holm for v in verdicts.values()] == pytest.approx([2 * p, 2 * p])


def test_only_seeds_present_in_both_rows_are_paired(tmp_path, sweeps):
    sweep_files(sweeps, "emb", "      input_emb: rays,fourier\n      seed: 0,1,2\n",
                "findings:\n  - above: [rays, fourier]\n")
    root = tmp_path / "emb"
    ious(root, "input_emb", {"rays": [35, 25, 45], "fourier": [30]})
    write_run(root, ["input_emb=fourier", "seed=1"], None, status="failed", sweep_name="emb")
    v = verdicts_of(root, sweeps)["rays above fourier"]
    assert v.verdict == "undecided" and v.reason == "1 paired seed (seed 0): a test needs 2"
    assert v.comparison.test is None and v.p is None


def test_a_finding_naming_a_row_the_sweep_lacks_says_so(tmp_path, sweeps):
    sweep_files(sweeps, "emb", "      input_emb: rays,fourier\n      seed: 0,1\n",
                "findings:\n  - above: [rays, petr]\n  - above: [rays, fourier]\n")
    ious(tmp_path / "emb", "input_emb", {"rays": [35, 25], "fourier": [30, 21]})
    verdicts = verdicts_of(tmp_path / "emb", sweeps)
    assert verdicts["rays above petr"].verdict == "undecided"
    assert verdicts["rays above petr"].reason == "no row petr in this sweep (rows: rays, fourier)"
    assert verdicts["rays above fourier"].comparison.test is not None  # the rest are still tested


def test_a_row_whose_runs_differ_in_another_key_gets_no_test(tmp_path, sweeps):
    sweep_files(sweeps, "emb", "      input_emb: rays,fourier\n      seed: 0,1\n",
                "findings:\n  - above: [rays, fourier]\n")
    root = tmp_path / "emb"
    ious(root, "input_emb", {"fourier": [30, 21]})
    write_run(root, ["input_emb=rays", "seed=0", "trainer.max_steps=2500", "logger=csv"], 0.35, sweep_name="emb")
    write_run(root, ["input_emb=rays", "seed=1", "trainer.max_steps=3000"], 0.25, sweep_name="emb")
    findings = judge_sweep(load_runs(root), "emb", sweeps, metric="best.val/iou")
    reason = "row rays: its runs differ in trainer.max_steps (2500, 3000), not only in the seed"
    assert findings.verdicts[0].verdict == "undecided" and findings.verdicts[0].reason == reason
    (setting, comparison), = findings.differences  # fourier minus the reference rays
    assert setting == (("input_emb", "fourier"),) and comparison.reason == reason


def test_rows_trained_with_other_thread_counts_or_encoder_files_carry_a_caveat(tmp_path, sweeps):
    """Same config, another machine: the encoder file's bytes or the thread count differ, and with
    them the result by about a point, which pairing by seed does not remove. The test is still
    made; its verdict and its difference say so. Records that predate these keys say nothing."""
    sweep_files(sweeps, "emb", "      input_emb: rays,fourier\n      seed: 0,1,2\n",
                "findings:\n  - above: [rays, fourier]\n")
    here = {"torch_threads": 2, "encoder_weights": {"sha256": "0412f93f" + "0" * 56}}
    there = {"torch_threads": 1, "encoder_weights": {"sha256": "7c1a2b3d" + "0" * 56}}
    for name, machine_of_fourier_seed_2 in (("same", here), ("mixed", there), ("unrecorded", {})):
        root = tmp_path / name
        for seed, (a, b) in enumerate([(35, 30), (25, 20.5), (45, 39.5)]):
            write_run(root, ["input_emb=rays", f"seed={seed}"], a / 100, sweep_name="emb",
                      extra=here if name != "unrecorded" else {})
            write_run(root, ["input_emb=fourier", f"seed={seed}"], b / 100, sweep_name="emb",
                      extra=machine_of_fourier_seed_2 if seed == 2 else here if name != "unrecorded" else {})
    assert verdicts_of(tmp_path / "same", sweeps)["rays above fourier"].comparison.note == ""
    assert verdicts_of(tmp_path / "unrecorded", sweeps)["rays above fourier"].comparison.note == ""
    mixed = verdicts_of(tmp_path / "mixed", sweeps)["rays above fourier"]
    assert mixed.verdict == "reproduced" and mixed.comparison.test.mean == pytest.approx(5.0)
    assert mixed.comparison.note == ("the paired runs were trained with 2 thread counts (1, 2) and 2 encoder files "
                                     "(0412f93f, 7c1a2b3d): a machine's offset is not paired out")
    findings = judge_sweep(load_runs(tmp_path / "mixed"), "emb", sweeps, metric="best.val/iou")
    text = findings_markdown(findings)
    assert text.count("(caveat: the paired runs were trained with 2 thread counts") == 2  # difference and verdict


def test_equivalence_within_a_margin(tmp_path, sweeps):
    sweep_files(sweeps, "q", "      query: coords_radial,coords,learned\n      seed: 0,1,2,3\n",
                "findings:\n  - equivalent: [coords_radial, coords]\n    margin: 2.0\n"
                "  - equivalent: [coords_radial, learned]\n    margin: 2.0\n")
    ious(tmp_path / "q", "query", {"coords_radial": [30, 20, 25, 35], "coords": [29.5, 20.4, 24.8, 34.5],
                                   "learned": [20, 14, 12, 30]}, name="q")
    verdicts = verdicts_of(tmp_path / "q", sweeps, "q")
    close = verdicts["coords_radial within ± 2 of coords"]
    assert close.verdict == "reproduced" and close.p < 0.05 and close.ci_level == pytest.approx(0.90)
    assert close.paper == "+0.3 (35.4 vs 35.1)"
    far = verdicts["coords_radial within ± 2 of learned"]  # differences 10, 6, 13, 5: beyond the margin
    assert far.verdict == "reversed" and far.reason.startswith("the 95 % CI [")


def test_equivalence_with_a_wide_interval_is_undecided(tmp_path, sweeps):
    sweep_files(sweeps, "m", "      latents.M: 32,256\n      seed: 0,1,2\n",
                "findings:\n  - equivalent: [\"256\", \"32\"]\n    margin: 2.0\n")
    ious(tmp_path / "m", "latents.M", {"32": [30, 20, 25], "256": [33, 18, 25]}, name="m")  # 3, -2, 0
    v = verdicts_of(tmp_path / "m", sweeps, "m")["256 within ± 2 of 32"]
    assert v.verdict == "undecided" and v.reason == "the 90 % CI is not inside ± 2 (TOST p ≥ 0.05)"
    assert v.paper == "Fig. 3 (nuScenes): no clear trend in M"


def test_a_rising_trend_tests_the_ends_and_counts_monotone_seeds(tmp_path, sweeps):
    sweep_files(sweeps, "n", "      latents.N: 32,128,256\n      seed: 0,1,2\n",
                "reference: \"128\"\nfindings:\n  - rising: latents.N\n")
    ious(tmp_path / "n", "latents.N", {"32": [20, 21, 19], "128": [25, 27, 22], "256": [30, 26, 28]}, name="n")
    findings = judge_sweep(load_runs(tmp_path / "n"), "n", sweeps, metric="best.val/iou")
    (v,) = findings.verdicts
    assert v.label == "rising with latents.N (256 − 32)" and v.comparison.test.mean == pytest.approx(8.0)
    assert v.verdict == "reproduced" and v.reason == "rising at every step in 2 of 3 seeds"  # seed 1 dips at 256
    assert findings.reference == (("latents.N", "128"),)
    assert [s[0][1] for s, _ in findings.differences] == ["32", "256"]


def test_the_reference_row_is_the_grids_first_value(tmp_path, sweeps):
    sweep_files(sweeps, "emb", "      seed: 0,1\n      input_emb: fourier,rays\n", "findings: []\n")
    ious(tmp_path / "emb", "input_emb", {"rays": [35, 25], "fourier": [30, 21]})
    findings = judge_sweep(load_runs(tmp_path / "emb"), "emb", sweeps, metric="best.val/iou")
    assert findings.reference == (("input_emb", "fourier"),)
    (setting, comparison), = findings.differences
    assert setting == (("input_emb", "rays"),) and comparison.test.mean == pytest.approx(4.5)


# ---- the report ------------------------------------------------------------------------------

def test_report_has_the_findings_section_and_lists_a_damaged_record(tmp_path, sweeps):
    sweep_files(sweeps, "emb", "      input_emb: rays,fourier,petr\n      seed: 0,1,2\n",
                "findings:\n  - above: [rays, fourier]\n  - above: [rays, petr]\n  - above: [rays, plucker]\n")
    root = tmp_path / "emb"
    ious(root, "input_emb", {"rays": [35, 25, 45], "fourier": [30, 20.5, 39.5], "petr": [34]})
    damaged = root / "input_emb=petr,seed=1"
    (damaged / ".hydra").mkdir(parents=True)
    (damaged / ".hydra" / "overrides.yaml").write_text("- input_emb=petr\n- seed=1\n")  # Hydra's record of the point
    (damaged / "metrics.json").write_text('{"status": "ok", "overr')  # cut short mid-write
    out = write_report(root, tmp_path / "out", sweeps_dir=sweeps, docs_dir=tmp_path / "docs")
    text = out["markdown"].read_text()
    assert "9 runs in the sweep: 7 ok, 1 missing, 1 damaged." in text  # petr seed 2 was never started
    assert f"- {damaged / 'metrics.json'}: not valid JSON (" in text
    assert "### Paired differences from rays" in text
    assert "| fourier | -5.0 [-6.2, -3.8] | 3 | 0.003 | -4.9 |" in text
    assert "| petr | — (1 paired seed (seed 0): a test needs 2) | 1 | — | -0.6 |" in text
    assert "| finding | paper (nuScenes) | ours: mean difference [CI] | seeds | p | Holm p | verdict |" in text
    # the one tested claim is a family of one: Holm leaves its p
    assert "| rays above fourier | +4.9 (35.4 vs 30.5) | +5.0 [+3.8, +6.2] | 3 | 0.003 | 0.003 | reproduced |" in text
    assert ("| rays above petr | +0.6 (35.4 vs 34.8) | — | 1 | — | — | undecided: 1 paired seed (seed 0): a test "
            "needs 2 |") in text
    assert ("| rays above plucker | — | — | 0 | — | — | undecided: no row plucker in this sweep (rows: rays, fourier, "
            "petr) |") in text
    assert "### Findings" in out["docs_page"].read_text()


def test_a_sweep_without_claims_says_so(tmp_path, sweeps):
    ious(tmp_path / "emb", "input_emb", {"rays": [35, 25], "fourier": [30, 21]})
    text = write_report(tmp_path / "emb", tmp_path / "out", sweeps_dir=sweeps)["markdown"].read_text()
    assert f"No claims for this sweep: there is no `{sweeps / 'findings' / 'emb.yaml'}`." in text
    assert "| fourier | -4.5 [-10.9, +1.9] | 2 | 0.070 | -4.9 |" in text  # reference: the first row, rays


def test_the_findings_page_tests_a_trend_over_the_grids_range_not_the_values_that_ran(tmp_path, sweeps):
    """The grid's largest N has no run yet: the trend is undecided, as on the sweep's own page,
    not narrowed to the values that ran."""
    sweep_files(sweeps, "n", "      latents.N: 32,128,256\n      seed: 0,1\n", "findings:\n  - rising: latents.N\n")
    multirun = tmp_path / "multirun"
    ious(multirun / "n", "latents.N", {"32": [20, 21], "128": [25, 27]}, name="n")
    text = write_findings(multirun, sweeps_dir=sweeps)["markdown"].read_text()
    assert "| n | rising with latents.N (256 − 32) |" in text and "undecided: row 256 has no finished run" in text
    page = write_report(multirun / "n", sweeps_dir=sweeps)["markdown"].read_text()
    assert "| rising with latents.N (256 − 32) |" in page and "undecided: row 256 has no finished run" in page


def test_the_findings_page_holds_every_sweep_and_names_those_without_runs(tmp_path, sweeps):
    sweep_files(sweeps, "emb", "      input_emb: rays,fourier\n      seed: 0,1,2\n",
                "findings:\n  - above: [rays, fourier]\n")
    sweep_files(sweeps, "n", "      latents.N: 32,256\n      seed: 0,1\n", "findings:\n  - rising: latents.N\n")
    sweep_files(sweeps, "q", "      query: coords,learned\n      seed: 0,1\n",
                "findings:\n  - above: [coords, learned]\n")
    multirun = tmp_path / "multirun"
    ious(multirun / "emb", "input_emb", {"rays": [35, 25, 45], "fourier": [30, 20.5, 39.5]})
    ious(multirun / "n", "latents.N", {"32": [20], "256": [30]}, name="n")
    out = write_findings(multirun, docs_dir=tmp_path / "docs", sweeps_dir=sweeps)
    text = out["markdown"].read_text()
    assert out["markdown"] == multirun / "findings.md"
    assert "2 findings of 2 sweeps: 1 reproduced, 1 undecided." in text
    assert ("| sweep | finding | paper (nuScenes) | ours: mean difference [CI] | seeds | p | Holm p | verdict |"
            in text)
    # one claim in its sweep: Holm leaves its p as it is; the claim without a test has no p
    assert ("| emb | rays above fourier | +4.9 (35.4 vs 30.5) | +5.0 [+3.8, +6.2] | 3 | 0.003 | 0.003 "
            "| reproduced |") in text
    assert "| n | rising with latents.N (256 − 32) | Fig. 3 (nuScenes): IoU rises with N from 64 to 512 | — | 1 | — | — |" in text
    assert "| n | rising with latents.N (256 − 32) |" in text
    assert text.rstrip().endswith("runs one): `q`.")
    page = out["docs_page"].read_text()
    assert page.startswith("# Findings: the paper's claims on our runs\n")
    assert f"- Command: `python src/report.py --findings {multirun} --docs {tmp_path / 'docs'}`" in page
    assert page.endswith(text)
    # from the run records kept beside the docs pages, the plain table elsewhere: the command says where
    out = write_findings(multirun, tmp_path / "elsewhere", docs_dir=tmp_path / "docs", sweeps_dir=sweeps)
    assert out["markdown"] == tmp_path / "elsewhere" / "findings.md"
    assert (f"- Command: `python src/report.py --findings {multirun} --out {tmp_path / 'elsewhere'} "
            f"--docs {tmp_path / 'docs'}`") in out["docs_page"].read_text()


@pytest.mark.slow  # subprocess CLI runs
def test_cli_damaged_record_and_bad_findings_file_give_one_line(tmp_path, sweeps):
    root = tmp_path / "emb"
    ious(root, "input_emb", {"rays": [35, 25], "fourier": [30, 21]})
    run = root / "input_emb=rays,seed=0" / "metrics.json"
    run.write_text(json.dumps({"status": "ok"}))  # no overrides: not a record of a run
    sweeps.mkdir()
    result = run_cli([str(root), "--out", str(tmp_path / "o"), "--sweeps-dir", str(sweeps)], tmp_path,
                     script="report.py")
    assert f"- {run}: missing 'status' or 'overrides'" in result.stdout
    sweep_files(sweeps, "emb", "      input_emb: rays,fourier\n      seed: 0,1\n", "findings:\n  - rays > fourier\n")
    result = run_cli([str(root), "--out", str(tmp_path / "o"), "--sweeps-dir", str(sweeps)], tmp_path,
                     script="report.py", check=False)
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert result.stderr.strip() == (f"report.py: {sweeps / 'findings' / 'emb.yaml'}: 'rays > fourier' is not a "
                                     "finding: write {above: [a, b]}, {rising: key} or {equivalent: [a, b], "
                                     "margin: m} (m > 0, in IoU points)")
    result = run_cli(["--findings", str(tmp_path / "multirun"), "--sweeps-dir", str(sweeps)], tmp_path,
                     script="report.py", check=False)
    assert result.returncode == 1 and result.stderr.strip() == f"report.py: multirun dir {tmp_path / 'multirun'} does not exist"
