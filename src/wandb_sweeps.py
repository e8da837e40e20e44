"""Write the W&B sweep files from the Hydra sweeps: `python src/wandb_sweeps.py [--check]`.

sweeps/wandb/<name>.yaml is generated from sweeps/<name>.yaml (lara.wandb_sweeps); --check
changes nothing and exits 1 naming the files that are out of date.
"""

import argparse
import sys

from lara.wandb_sweeps import stale_files, write_all


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="change nothing; exit 1 if a file is out of date")
    args = parser.parse_args(argv)
    if args.check:
        stale = stale_files()
        for path in stale:
            print(f"out of date: {path} (run python src/wandb_sweeps.py)", file=sys.stderr)
        return 1 if stale else 0
    for path in write_all():
        print(f"{'wrote' if path.exists() else 'removed'} {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
