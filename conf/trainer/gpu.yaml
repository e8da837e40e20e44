defaults:
  - default
accelerator: gpu              # precision: default.yaml's null, bf16-mixed on a GPU (an experiment may pin 32)
devices: 1
