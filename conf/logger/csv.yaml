# metrics.csv in the run directory; no account needed.
kind: csv
