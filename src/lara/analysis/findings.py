"""Claims about a sweep, tested on its runs paired by seed: each row's difference from the
reference row, and a verdict for each of the paper's findings the sweep can test.

A sweep's claims sit in sweeps/findings/<sweep>.yaml, not in the sweep file: every key of a sweep
file enters the config of each of its runs, and a finished point whose config has changed is
trained again (lara.training.resume), so writing a claim down would re-run the sweep.

    reference: "128"                       # optional: the row the differences are taken from
                                           # (default: the first value of the swept key in the grid)
    findings:
      - above: [rays, fourier]             # IoU(rays) - IoU(fourier) > 0
      - rising: latents.N                  # IoU(largest N) - IoU(smallest N) > 0, and per-seed monotonicity
      - equivalent: [coords_radial, coords]
        margin: 2.0                        # no difference beyond +-2 IoU points

Two rows are compared on the seeds both finished, one difference per seed (DESIGN.md: a claim
rests on runs paired by seed and an interval). Verdicts at alpha = 0.05: `reproduced`
(significant in the claimed direction; `equivalent`: the 90 % CI inside +-margin, i.e. TOST),
`reversed` (significant the other way; `equivalent`: the 95 % CI beyond the margin), or
`undecided` with the reason: not significant, fewer than 2 paired seeds, a row the sweep lacks,
runs of a row that differ in a key other than the swept one and the seed. Values in percent.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path

import yaml

from lara.analysis.paper import PAPER_FINDINGS, PAPER_IOU
from lara.analysis.runs import (
    SEED_KEY,
    Run,
    counted_statuses,
    is_number,
    load_runs,
    metric_percent,
    placed,
    seed_of,
    setting_label,
    setting_of,
    setting_sort_key,
    swept_keys,
    sweep_grid,
    with_grid_points,
)
from lara.analysis.stats import PairedTest, holm_adjusted, paired_t, tost_p
from lara.records import config_changes, is_result_neutral

ALPHA = 0.05
KINDS = ("above", "rising", "equivalent")
FINDINGS_DIR = "findings"  # below the sweeps dir: sweeps/findings/<sweep>.yaml
REPRODUCED, REVERSED, UNDECIDED = "reproduced", "reversed", "undecided"
FORMS = "{above: [a, b]}, {rising: key} or {equivalent: [a, b], margin: m} (m > 0, in IoU points)"

Setting = tuple[tuple[str, str], ...]  # ((key, value), ...), as lara.analysis.runs.setting_of


@dataclass(frozen=True)
class Claim:
    kind: str  # above | rising | equivalent
    rows: tuple[str, ...] = ()  # above, equivalent: (a, b), the values of the swept key; a minus b
    key: str | None = None  # rising: the swept key
    margin: float | None = None  # equivalent: in IoU points

    @property
    def label(self) -> str:
        if self.kind == "above":
            return f"{self.rows[0]} above {self.rows[1]}"
        if self.kind == "equivalent":
            return f"{self.rows[0]} within ± {self.margin:g} of {self.rows[1]}"
        return f"rising with {self.key}"


def parse_claim(item, where: str) -> Claim:
    """One item of a findings file's `findings:` list; ValueError naming the file when malformed."""
    kinds = [k for k in KINDS if isinstance(item, dict) and k in item]
    if len(kinds) == 1:
        kind = kinds[0]
        value = item[kind]
        if kind == "rising" and isinstance(value, str) and set(item) == {kind}:
            return Claim(kind, key=value)
        pair = isinstance(value, list) and len(value) == 2 and str(value[0]) != str(value[1])
        if kind == "above" and pair and set(item) == {kind}:
            return Claim(kind, (str(value[0]), str(value[1])))
        margin = item.get("margin")
        if (kind == "equivalent" and pair and set(item) == {kind, "margin"} and isinstance(margin, (int, float))
                and margin > 0):
            return Claim(kind, (str(value[0]), str(value[1])), margin=float(margin))
    raise ValueError(f"{where}: {item!r} is not a finding: write {FORMS}")


@dataclass
class SweepClaims:
    """A findings file: its claims and, if it names one, the reference row."""

    path: Path
    claims: list[Claim]
    reference: str | None = None


def claims_path(sweep: str, sweeps_dir: str | Path) -> Path:
    return Path(sweeps_dir) / FINDINGS_DIR / f"{sweep}.yaml"


def load_claims(sweep: str, sweeps_dir: str | Path) -> SweepClaims | None:
    """sweeps_dir/findings/<sweep>.yaml, or None when the sweep has none."""
    path = claims_path(sweep, sweeps_dir)
    if not path.is_file():
        return None
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ValueError(f"{path}: not valid YAML ({err})") from err
    if not isinstance(data, dict) or set(data) - {"reference", "findings"} or not isinstance(
            data.get("findings", []), list):
        raise ValueError(f"{path}: a findings file holds `reference: <row>` and a `findings:` list of {FORMS}")
    reference = data.get("reference")
    return SweepClaims(path, [parse_claim(item, str(path)) for item in data.get("findings") or []],
                       None if reference is None else str(reference))


@dataclass
class SweepRows:
    """The metric of each counted run by setting and seed, and the settings whose runs cannot be paired."""

    keys: list[str]  # the swept keys
    settings: list[Setting]  # every setting with a run dir or a planned point, in table order
    values: dict[Setting, dict[str, float]]  # setting -> {seed: metric in %} of its counted runs
    problems: dict[Setting, str] = field(default_factory=dict)  # setting -> why its runs cannot be paired
    # setting -> {seed: (thread count, sha256 of the encoder file or None)} of the runs that record them
    trained_with: dict[Setting, dict[str, tuple[int, str | None]]] = field(default_factory=dict)


def sweep_rows(runs: list[Run], keys: list[str], metric: str, include_capped: bool = False) -> SweepRows:
    counted = counted_statuses(include_capped)
    members: dict[Setting, list[Run]] = {}
    for run in placed(runs):
        members.setdefault(setting_of(run, keys), []).append(run)
    values, problems, trained_with = {}, {}, {}
    for setting, group in members.items():
        ok = [r for r in group if r.status in counted]
        problem = _mixed_keys(ok, keys) or _repeated_seeds(ok)
        if problem:
            problems[setting] = f"row {setting_label(setting)}: {problem}"
        values[setting] = {seed_of(r): metric_percent(r, metric) for r in ok}
        trained_with[setting] = {seed_of(r): how for r in ok if (how := _trained_with(r)) is not None}
    return SweepRows(keys, sorted(members, key=setting_sort_key), values, problems, trained_with)


def _trained_with(run: Run) -> tuple[int, str | None] | None:
    """(threads, encoder file sha256) of a run; None for a record made before they were recorded."""
    record = run.record
    if record is None or record.torch_threads is None:
        return None
    return int(record.torch_threads), (record.encoder_weights or {}).get("sha256")


def _mixed_training(rows: SweepRows, a: Setting, b: Setting, seeds: tuple[str, ...]) -> str:
    """What the paired runs of rows a and b differ in besides their config: a thread count or an
    encoder file (another machine's pretraining). Runs that differ only there are not bit-for-bit
    re-runs of each other, and their difference carries the offset (measured: about a point,
    docs/trainability.md), which pairing by seed does not remove."""
    hows = [rows.trained_with.get(s, {}).get(seed) for s in (a, b) for seed in seeds]
    hows = [h for h in hows if h is not None]
    threads = sorted({h[0] for h in hows})
    files = sorted({h[1][:8] if h[1] else "none" for h in hows})
    parts = []
    if len(threads) > 1:
        parts.append(f"{len(threads)} thread counts ({', '.join(map(str, threads))})")
    if len(files) > 1:
        parts.append(f"{len(files)} encoder files ({', '.join(files)})")
    if not parts:
        return ""
    return f"the paired runs were trained with {' and '.join(parts)}: a machine's offset is not paired out"


def _mixed_keys(runs: list[Run], keys: list[str]) -> str:
    # A row whose runs differ in another key (trainer.max_steps, a recipe) is not one setting:
    # its seeds would pair unlike runs.
    others = sorted({k for r in runs for k in r.overrides
                     if k not in keys and k != SEED_KEY and not is_result_neutral(k)})
    differ = []
    for key in others:
        seen = sorted({r.overrides.get(key, "(unset)") for r in runs})
        if len(seen) > 1:
            differ.append(f"{key} ({', '.join(seen)})")
    if not differ:
        differ = _config_differences(runs)
    return f"its runs differ in {'; '.join(differ)}, not only in the seed" if differ else ""


def _config_differences(runs: list[Run]) -> list[str]:
    # Runs of one point trained by different code (records restored from another checkout's sweep,
    # lara.analysis.run_archive) share their overrides but may not share their config.
    configs = [{k: v for k, v in r.record.config.items() if k != SEED_KEY}
               for r in runs if r.record is not None and r.record.config]
    changes = {change for config in configs[1:] for change in config_changes(configs[0], config)}
    return sorted(f"config {change}" for change in changes)


def _repeated_seeds(runs: list[Run]) -> str:
    twice = sorted(seed for seed, n in Counter(seed_of(r) for r in runs).items() if n > 1)
    return f"more than one run of seed {', '.join(twice)}" if twice else ""


def _seed_order(seed: str):
    return (0, float(seed), "") if is_number(seed) else (1, 0.0, seed)


@dataclass(frozen=True)
class Comparison:
    """Row a minus row b on the seeds both finished: the test, or why there is none."""

    seeds: tuple[str, ...] = ()
    test: PairedTest | None = None
    reason: str = ""
    note: str = ""  # a caveat of the test: its runs were trained with other thread counts or encoder files


def compare(rows: SweepRows, a: Setting, b: Setting) -> Comparison:
    for setting in (a, b):
        label = setting_label(setting)
        if setting not in rows.settings:
            known = ", ".join(setting_label(s) for s in rows.settings)
            return Comparison(reason=f"no row {label} in this sweep (rows: {known})")
        if setting in rows.problems:
            return Comparison(reason=rows.problems[setting])
        if not rows.values[setting]:
            return Comparison(reason=f"row {label} has no finished run")
    seeds = tuple(sorted(set(rows.values[a]) & set(rows.values[b]), key=_seed_order))
    if len(seeds) < 2:
        which = f" (seed {seeds[0]})" if seeds else ""
        return Comparison(seeds, reason=f"{len(seeds)} paired seed{'' if len(seeds) == 1 else 's'}{which}: "
                                        "a test needs 2")
    return Comparison(seeds, paired_t([rows.values[a][s] - rows.values[b][s] for s in seeds]),
                      note=_mixed_training(rows, a, b, seeds))


@dataclass(frozen=True)
class Verdict:
    label: str  # the claim, as the table names it
    paper: str  # the paper's effect: "+4.9 (35.4 vs 30.5)", or its words where the figure has no numbers
    comparison: Comparison
    verdict: str  # reproduced | reversed | undecided
    reason: str = ""  # why undecided; for a trend, the seeds' monotonicity
    p: float | None = None  # the p that decides: two-sided t (above, rising), TOST (equivalent)
    ci_level: float = 1 - ALPHA  # of the interval shown
    p_holm: float | None = None  # p adjusted over the sweep's tested claims (Holm): the family-wise reading


def paper_gap(key: str, a: str, b: str) -> float | None:
    """The paper's IoU of row a minus row b (PAPER_IOU), None where it has no number for one."""
    paper = PAPER_IOU.get((key, a)), PAPER_IOU.get((key, b))
    return None if None in paper else paper[0] - paper[1]


def paper_effect(claim: Claim, key: str | None) -> str:
    gap = paper_gap(key, *claim.rows) if claim.rows else None
    if gap is not None:
        return f"{gap:+.1f} ({PAPER_IOU[(key, claim.rows[0])]:.1f} vs {PAPER_IOU[(key, claim.rows[1])]:.1f})"
    finding = PAPER_FINDINGS.get(key)
    return finding.removeprefix("paper ") if finding else "—"


def judge(claim: Claim, rows: SweepRows, alpha: float = ALPHA) -> Verdict:
    """The verdict of one claim on a sweep's rows."""
    key = rows.keys[0] if len(rows.keys) == 1 else None
    paper = paper_effect(claim, claim.key or key)
    if key is None:
        varies = " and ".join(rows.keys) or "no key"
        return Verdict(claim.label, paper, Comparison(), UNDECIDED,
                       f"a claim names the rows of one swept key; this sweep varies {varies}")
    if claim.kind == "rising":
        return _judge_trend(claim, rows, key, paper, alpha)
    a, b = (((key, value),) for value in claim.rows)
    comparison = compare(rows, a, b)
    if claim.kind == "above":
        return _directional(claim.label, paper, comparison, alpha)
    test = comparison.test
    if test is None:
        return Verdict(claim.label, paper, comparison, UNDECIDED, comparison.reason, ci_level=1 - 2 * alpha)
    p = tost_p(test, claim.margin)
    low, high = test.interval(1 - alpha)
    margin = f"± {claim.margin:g}"
    if p < alpha:
        verdict, reason = REPRODUCED, ""
    elif low > claim.margin or high < -claim.margin:
        verdict, reason = REVERSED, f"the {100 * (1 - alpha):g} % CI [{low:+.1f}, {high:+.1f}] lies beyond {margin}"
    else:
        verdict, reason = UNDECIDED, f"the {100 * (1 - 2 * alpha):g} % CI is not inside {margin} (TOST p ≥ {alpha:g})"
    return Verdict(claim.label, paper, comparison, verdict, reason, p, 1 - 2 * alpha)


def _directional(label: str, paper: str, comparison: Comparison, alpha: float, note: str = "") -> Verdict:
    test = comparison.test
    if test is None:
        return Verdict(label, paper, comparison, UNDECIDED, comparison.reason)
    if test.p < alpha:
        return Verdict(label, paper, comparison, REPRODUCED if test.mean > 0 else REVERSED, note, test.p)
    reason = f"not significant (p ≥ {alpha:g})" + (f"; {note}" if note else "")
    return Verdict(label, paper, comparison, UNDECIDED, reason, test.p)


def _judge_trend(claim: Claim, rows: SweepRows, key: str, paper: str, alpha: float) -> Verdict:
    """rising: the largest value minus the smallest, paired by seed; and in how many seeds the IoU
    rises at every step (a trend can hold between the ends and not in between)."""
    if claim.key != key:
        return Verdict(claim.label, paper, Comparison(), UNDECIDED, f"the sweep varies {key}, not {claim.key}")
    numeric = [s for s in rows.settings if is_number(s[0][1])]  # ascending (setting_sort_key)
    if len(numeric) < 2:
        return Verdict(claim.label, paper, Comparison(), UNDECIDED,
                       f"{key} takes {len(numeric)} numeric value(s): a trend needs 2")
    lo, hi = numeric[0], numeric[-1]
    label = f"rising with {key} ({hi[0][1]} − {lo[0][1]})"
    note = ""
    if not any(s in rows.problems for s in numeric):
        seeds = set.intersection(*(set(rows.values[s]) for s in numeric))
        rising = [seed for seed in seeds
                  if all(rows.values[s][seed] < rows.values[t][seed] for s, t in zip(numeric, numeric[1:]))]
        note = f"rising at every step in {len(rising)} of {len(seeds)} seeds" if seeds else ""
    return _directional(label, paper, compare(rows, hi, lo), alpha, note)


@dataclass
class SweepFindings:
    """What lara.analysis.report prints under a sweep's table: the differences and the verdicts."""

    name: str
    metric: str
    rows: SweepRows
    reference: Setting | None
    differences: list[tuple[Setting, Comparison]]  # each other row minus the reference
    verdicts: list[Verdict]
    claims_path: Path  # where the sweep's claims are, or would be
    has_claims: bool


def reference_setting(rows: SweepRows, grid: dict[str, list[str]], reference: str | None) -> Setting | None:
    """The findings file's `reference`, else the first value of each swept key in the grid, else
    the first row."""
    if not rows.settings:
        return None
    firsts = {k: grid[k][0] for k in rows.keys if k in grid}
    if reference is not None and len(rows.keys) == 1:
        firsts[rows.keys[0]] = reference
    if len(firsts) == len(rows.keys) and rows.keys:
        return tuple((k, firsts[k]) for k in rows.keys)
    return rows.settings[0]


def judge_sweep(runs: list[Run], name: str, sweeps_dir: str | Path, metric: str,
                include_capped: bool = False) -> SweepFindings:
    """The sweep's paired differences from its reference row and the verdicts of its claims
    (sweeps_dir/findings/<name>.yaml). The swept keys are the grid's (sweeps_dir/<name>.yaml), so
    a row whose runs differ in another key is named as such; without a sweep file, the runs'."""
    sweeps_dir = Path(sweeps_dir)
    grid = sweep_grid(name, sweeps_dir) if (sweeps_dir / f"{name}.yaml").is_file() else {}
    claims = load_claims(name, sweeps_dir)
    keys = [k for k, v in grid.items() if k != SEED_KEY and len(v) > 1] if grid else swept_keys(runs)
    rows = sweep_rows(runs, keys, metric, include_capped)
    reference = reference_setting(rows, grid, claims.reference if claims else None)
    differences = [(s, compare(rows, s, reference)) for s in rows.settings if s != reference] if reference else []
    verdicts = [judge(claim, rows) for claim in claims.claims] if claims else []
    verdicts = [replace(v, p_holm=p) for v, p in zip(verdicts, holm_adjusted([v.p for v in verdicts]))]
    return SweepFindings(name, metric, rows, reference, differences, verdicts, claims_path(name, sweeps_dir),
                         claims is not None)


# ---- markdown ---------------------------------------------------------------------------------

def _p(p: float | None) -> str:
    if p is None:
        return "—"
    return "< 0.001" if p < 0.001 else f"{p:.3f}"


def _difference(comparison: Comparison, confidence: float) -> str:
    if comparison.test is None:
        return "—"
    low, high = comparison.test.interval(confidence)
    return f"{comparison.test.mean:+.1f} [{low:+.1f}, {high:+.1f}]"


def _shown(path: Path) -> str:
    from lara.paths import REPO

    return str(path.relative_to(REPO)) if path.is_relative_to(REPO) else str(path)


TESTS = ("`above` and `rising` (largest minus smallest value) by a two-sided paired t-test, with its 95 % CI; "
         "`equivalent` by two one-sided tests within its margin (TOST), with its 90 % CI and the TOST p")
HOLM = ("The verdict reads each claim alone; `Holm p` adjusts the p over the tested claims of its sweep "
        "(Holm's step-down method), so a verdict whose Holm p is ≥ α would not hold if the sweep's claims "
        "were read as one family")


def verdict_table(verdicts: list[tuple[str, Verdict]]) -> list[str]:
    """The findings table; a sweep column when the (sweep, verdict) pairs name sweeps."""
    sweep = any(name for name, _ in verdicts)
    lines = [("| sweep " if sweep else "") + "| finding | paper (nuScenes) | ours: mean difference [CI] | seeds | p "
             "| Holm p | verdict |",
             ("| --- " if sweep else "") + "| --- | --- | ---: | ---: | ---: | ---: | --- |"]
    for name, v in verdicts:
        ci = _difference(v.comparison, v.ci_level)
        if v.comparison.test and v.ci_level != 1 - ALPHA:  # the equivalence tests' 90 % interval
            ci += f" ({100 * v.ci_level:g} %)"
        verdict = f"{v.verdict}: {v.reason}" if v.reason else v.verdict
        if v.comparison.note:
            verdict += f" (caveat: {v.comparison.note})"
        lines.append((f"| {name} " if sweep else "")
                     + f"| {v.label} | {v.paper} | {ci} | {len(v.comparison.seeds)} | {_p(v.p)} | {_p(v.p_holm)} "
                     f"| {verdict} |")
    return lines


def findings_markdown(findings: SweepFindings) -> str:
    """The report's sections: paired differences from the reference row, and the findings."""
    lines = []
    rows = findings.rows
    if findings.differences:
        ref = setting_label(findings.reference)
        key = rows.keys[0] if len(rows.keys) == 1 else None
        lines += [
            f"### Paired differences from {ref}",
            "",
            f"Each row minus the reference row `{ref}`, in IoU points, on the seeds both finished: mean "
            "[95 % CI] (Student t, n − 1 degrees of freedom) and the two-sided p.",
            "",
            f"| {' / '.join(rows.keys) or 'setting'} | difference (ours) [95 % CI] | seeds | p | paper (nuScenes) |",
            "| --- | ---: | ---: | ---: | ---: |",
        ]
        for setting, comparison in findings.differences:
            gap = paper_gap(key, setting[0][1], findings.reference[0][1]) if key else None
            cell = _difference(comparison, 0.95) if comparison.test else f"— ({comparison.reason})"
            if comparison.note:
                cell += f" (caveat: {comparison.note})"
            lines.append(f"| {setting_label(setting)} | {cell} | {len(comparison.seeds)} "
                         f"| {_p(comparison.test.p if comparison.test else None)} "
                         f"| {'—' if gap is None else f'{gap:+.1f}'} |")
        lines.append("")
    lines += ["### Findings", ""]
    if not findings.has_claims:
        lines.append(f"No claims for this sweep: there is no `{_shown(findings.claims_path)}`.")
    else:
        lines += [f"The claims of `{_shown(findings.claims_path)}`, tested at α = {ALPHA:g} on the seeds both rows "
                  f"finished: {TESTS}. {HOLM}. Differences in IoU points.", "", *verdict_table(
                      [("", v) for v in findings.verdicts])]
    return "\n".join(lines) + "\n"


def all_findings(multirun_root: str | Path, sweeps_dir: str | Path, metric: str,
                 include_capped: bool = False) -> tuple[list[SweepFindings], list[str]]:
    """Every sweep with a findings file: judged where multirun_root/<sweep> holds runs; the names of
    the others."""
    judged, without_runs = [], []
    for path in sorted((Path(sweeps_dir) / FINDINGS_DIR).glob("*.yaml")):
        root = Path(multirun_root) / path.stem
        runs = load_runs(root) if root.is_dir() else []
        if runs:
            runs = with_grid_points(runs, path.stem, sweeps_dir, root)
            judged.append(judge_sweep(runs, path.stem, sweeps_dir, metric, include_capped))
        else:
            without_runs.append(path.stem)
    return judged, without_runs


def all_findings_markdown(judged: list[SweepFindings], without_runs: list[str], multirun_root: str | Path,
                          metric: str) -> str:
    """One table of the findings of every judged sweep, and the sweeps that have no runs."""
    verdicts = [(f.name, v) for f in judged for v in f.verdicts]
    counts = Counter(v.verdict for _, v in verdicts)
    tally = ", ".join(f"{counts[v]} {v}" for v in (REPRODUCED, REVERSED, UNDECIDED) if counts[v])
    lines = ["## Findings over all sweeps", ""]
    if verdicts:
        lines += [f"Metric: `{metric}`; {len(verdicts)} findings of {len(judged)} sweeps: {tally}. Each claim "
                  f"(sweeps/findings/<sweep>.yaml) tested at α = {ALPHA:g} on the seeds both rows finished: "
                  f"{TESTS}. {HOLM}. Differences in IoU points; a sweep's own report (`python src/report.py "
                  f"{Path(multirun_root) / '<sweep>'}`) has its table and every row's difference from its "
                  "reference row.", "", *verdict_table(verdicts)]
    else:
        lines.append(f"No sweep with findings has runs under `{multirun_root}`.")
    if without_runs:
        lines += ["", f"Sweeps with findings but no runs under `{multirun_root}` (`python src/train.py -m "
                      f"sweep=<sweep>` runs one): {', '.join(f'`{n}`' for n in without_runs)}."]
    return "\n".join(lines) + "\n"
