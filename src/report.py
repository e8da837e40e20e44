"""Sweep report: `python src/report.py multirun/<sweep> [--docs docs/results] [--beside multirun/<other>]`
-> report.md, report.csv, report.png (and the sweep's page in docs/results/; with --beside, another
sweep of the same grid as a column beside ours). report.md also holds every row's difference from
the reference row, paired by seed, and the verdicts of the sweep's findings (sweeps/findings/<sweep>.yaml).

All findings: `python src/report.py --findings multirun [--docs docs]` -> multirun/findings.md (and
docs/findings.md): one table of the findings of every sweep with runs under multirun/, and the
sweeps without runs.

With --docs, the runs' records also go to DIR/runs/<sweep>/ (lara.analysis.run_archive): from a clean
checkout `python src/report.py docs/results/runs/<sweep>` rebuilds the page's table, and
`python src/report.py multirun/<sweep> --restore docs/results/runs/<sweep>` puts the records back as
finished points, so `python src/train.py -m sweep=<sweep>` trains only the points they lack.

Reads only the runs' metrics.json files (see lara.analysis.report and lara.analysis.findings).
"""

import argparse
import sys

from lara.analysis.report import DEFAULT_METRIC, write_findings, write_report
from lara.analysis.run_archive import restore_runs


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("multirun_dir", help="a Hydra multirun dir, e.g. multirun/input_embeddings "
                                             "(with --findings: the dir that holds the sweeps' dirs, e.g. multirun)")
    parser.add_argument("--out", default=None, help="where to write the report (default: the multirun dir)")
    parser.add_argument("--metric", default=DEFAULT_METRIC,
                        help="section.name in metrics.json, e.g. best.val/iou, final.val/iou, test.test/iou")
    parser.add_argument("--include-capped", action="store_true",
                        help="count runs stopped by max_minutes (status capped) in the means (default: left out)")
    parser.add_argument("--docs", default=None, metavar="DIR",
                        help="also write DIR/<sweep>.md: the report with its command, commit, date and machine "
                             "(e.g. --docs docs/results); with --findings, DIR/findings.md (e.g. --docs docs)")
    parser.add_argument("--findings", action="store_true",
                        help="write findings.md (to --out, default MULTIRUN_DIR): one table of the findings of "
                             "every sweep in sweeps/findings/ whose dir MULTIRUN_DIR/<sweep> holds runs, paired by "
                             "seed, with their verdicts; the sweeps without runs are named")
    parser.add_argument("--beside", action="append", default=[], metavar="MULTIRUN_DIR",
                        help="another sweep of the same grid (e.g. multirun/input_embeddings_cpu beside "
                             "multirun/input_embeddings_geometry_free_cpu): its column beside ours; repeatable")
    parser.add_argument("--sweeps-dir", default=None, metavar="DIR",
                        help="where the sweep files are (default: the repo's sweeps/); the points of the sweep's "
                             "grid with no run dir are listed as not started, and DIR/findings/<sweep>.yaml holds "
                             "the sweep's findings")
    parser.add_argument("--restore", default=None, metavar="ARCHIVE_DIR",
                        help="copy the run records of ARCHIVE_DIR (docs/results/runs/<sweep>) into MULTIRUN_DIR as "
                             "finished points (a point that holds a metrics.json is left as it is), then report")
    args = parser.parse_args(argv)
    if args.restore and args.findings:
        parser.error("--restore fills one sweep's dir; give that dir, without --findings")
    if args.findings and args.beside:
        parser.error("--beside adds a column to one sweep's report; --findings reports every sweep")
    # A missing dir, a damaged file, a malformed findings file: one line naming it, not a traceback.
    try:
        if args.restore:
            restored, kept = restore_runs(args.restore, args.multirun_dir)
            print(f"restored {len(restored)} runs from {args.restore} into {args.multirun_dir}"
                  + (f"; {len(kept)} points there already held a run and were left as they were" if kept else ""))
        if args.findings:
            result = write_findings(args.multirun_dir, args.out, metric=args.metric,
                                    include_capped=args.include_capped, docs_dir=args.docs,
                                    sweeps_dir=args.sweeps_dir)
        else:
            result = write_report(args.multirun_dir, args.out, metric=args.metric,
                                  include_capped=args.include_capped, docs_dir=args.docs, beside=args.beside,
                                  sweeps_dir=args.sweeps_dir)
    except (OSError, ValueError) as err:
        sys.exit(f"report.py: {str(err).splitlines()[0] if str(err) else type(err).__name__}")
    print(result["markdown"].read_text())
    for kind in ("markdown", "csv", "plot", "curves", "docs_page"):
        if result.get(kind) is not None:  # curves need logger=csv runs
            print(f"{kind}: {result[kind]}")


if __name__ == "__main__":
    main()
