defaults:
  - default
accelerator: cpu
precision: 32
