"""W&B dashboards: `python src/dashboard.py --entity <you>` saves one workspace view per sweep.

    python src/dashboard.py --entity me                          # every known sweep
    python src/dashboard.py --entity me --sweep input_embeddings_cpu --sweep sensitivity_N_cpu
    python src/dashboard.py --entity me --dry-run                # print the views, no network

Needs `wandb login` and the network; offline it stops at once and says how to upload runs
(`wandb sync`). See lara.analysis.dashboard for the panels.
"""

import argparse
import json
import os
import sys

from omegaconf import OmegaConf

from lara.analysis.dashboard import DashboardOffline, build_workspace, known_sweeps, save_workspaces
from lara.paths import CONF_DIR

LOGGER_CONF = CONF_DIR / "logger" / "wandb.yaml"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--entity", default=os.environ.get("WANDB_ENTITY"),
                        help="W&B entity (user or team); default $WANDB_ENTITY")
    parser.add_argument("--project", default=OmegaConf.load(LOGGER_CONF).project,
                        help="W&B project (default: logger.project of conf/logger/wandb.yaml)")
    parser.add_argument("--sweep", action="append", choices=known_sweeps(),
                        help="sweep name (repeatable); default: all")
    parser.add_argument("--dry-run", action="store_true", help="print the workspace specs instead of saving")
    args = parser.parse_args(argv)
    if not args.entity:
        parser.error("--entity is required (or set WANDB_ENTITY)")
    sweeps = args.sweep or known_sweeps()
    if args.dry_run:
        for sweep in sweeps:
            spec = build_workspace(sweep, args.entity, args.project)._to_model().model_dump(by_alias=True,
                                                                                            exclude_none=True)
            print(json.dumps(spec, indent=1, default=str))
        return 0
    try:
        urls = save_workspaces(sweeps, args.entity, args.project)
    except DashboardOffline as err:
        print(f"dashboard: {err}", file=sys.stderr)
        return 2
    for sweep, url in zip(sweeps, urls):
        print(f"{sweep}: {url}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
