# LaRa lab: the training config. `python src/train.py` trains the CPU demo on SimScenes.
# Every group below is swappable from the command line, e.g. input_emb=plucker query=fourier.
defaults:
  - data: simscenes
  - grid: cpu
  - encoder: cpu
  - input_emb: rays
  - query: coords_radial
  - model: lara            # conf/model/lara.yaml: LaRa's arguments, read from the keys below
  - trainer: default
  - logger: wandb
  - launcher: basic
  - _self_
  - conventions: current   # current | v1 (the conventions the CPU tables in docs/results/ were measured with)
  - trainability: pretrained_residual  # what makes the model trainable, as changes to the paper's values above:
                               # pretrained_residual (the CPU recipe whose seeds agree: a SimScenes-pretrained encoder,
                               # pretrained once and cached, the residual decoder, lr 1e-3; no calibration outside the
                               # embeddings) | paper | init_std | residual | azimuth | azimuth_std (the azimuth-bias
                               # recipe of the `_cpu` tables) | all | the geometry-free candidates (docs/trainability.md)
  - experiment: null
  - sweep: null
  - optim_recipe: null     # official_code: the official code's later AdamW 1e-3, weight decay 1e-5, StepLR(20, 0.1)
  - debug: null            # fast_dev_run | overfit | limit | profiler (conf/debug/)

name: lara                 # run name (W&B run name, summary table title)
sweep_name: null           # set by sweep files: W&B group and multirun folder
seed: 0
max_minutes: null          # optional wall-clock cap on training: stops cleanly, validates, tests; status capped
run_test: true             # evaluate a checkpoint on the test split after fit
test_checkpoint: best      # best (by val IoU) | last (the end state; with weight averaging, the averaged weights):
                           # the checkpoint the test scores; with data.num_test larger than 200, the end state on
                           # a larger held-out set (report.py --metric test.test/iou compares runs by it)
ckpt_path: null            # resume training from this Lightning checkpoint
resume_finished: true      # in a sweep, skip a point whose output dir already has status ok and the same config
reuse_runs_from: []        # in a sweep, dirs (multirun/<sweep>, docs/results/runs/<sweep>) where a point with no run of
                           # its own takes a copy of a finished run of exactly its config instead of training it
                           # (lara.training.shared_runs): sweep files that share another sweep's reference row set it
existing_run: refuse       # a single run into a dir that holds a finished run: refuse | continue | rerun | overwrite
fail_for_test: false       # tests: raise right after setup to exercise the failure path
matmul_precision: high     # torch.set_float32_matmul_precision (TF32 on Ampere+ GPUs)
compile: false             # torch.compile the model: on the 2-core CPU, with malloc=keep, neither the paper-scale step
                           # nor the CPU demo's is faster (docs/performance.md); the first step compiles (minutes on a CPU)
malloc: auto               # keep | system | auto: glibc's malloc keeps freed memory in the process instead of giving it
                           # back (no page faults for the next step's blocks: the paper step 0.71x eager, 0.82x compiled
                           # on the 2-core CPU, docs/performance.md); auto = keep where glibc has it (Linux), system = as is
memory_limit_gib: auto     # refuse sizes whose attention scores for one step (estimated) exceed this many GiB:
                           # auto = this machine's memory (on a GPU, set the GPU's), null = no check

embed_dim: 128             # MLP_ray width (paper: 128)
latents:
  N: 128                   # number of latents (paper: 256)
  M: 128                   # latent width (official code: 256)
  L: 2                     # self-attention layers (official code: 4)
  cross_heads: 4           # input cross-attention heads (paper: 32)
  self_heads: 4            # self-attention heads (official code: 16)
  init_std: 0.02           # latent init N(0, std) clamped to [-2, 2] (official code: 0.02); trainability may change it
  init: normal             # normal | orthogonal (orthogonal rows with the RMS of init_std); docs/trainability.md
  compete: false           # latents compete for the tokens in the input cross-attention (slot attention)
  temperature: false       # a learned temperature per latent in the input cross-attention
  logit_scale: null        # a learned scale of every input cross-attention logit, started here (null: off)
  mlp_ratio: 1.0           # MLP hidden width / d_model (official code: 1)
decoder:
  heads: 4                 # decoder cross-attention heads (official code: 16)
  residual: false          # residual decoder cross-attention (paper: false); trainability may change it
  query_dim: 64            # MLP_bev width = BEV feature channels (official code: 256; paper: 128)
  query_downsample: 2      # queries on a grid q times coarser, upsampled before the BEV CNN (paper: 1)
  bev_cnn_width: 16        # BEV CNN stem width (paper/LSS: 64)
  output_prior: null       # start the output bias at logit(p), p the positive cells' share (null: torch's default init)
  logit_scale: null        # a learned scale of every decoder cross-attention logit, started here (null: off)
azimuth_bias:
  kappa: 0.0               # strength of the azimuth attention bias (0 = off, as the paper); trainability may change it
  learned: false           # learn kappa
  fade_steps: 0            # >0: scale the bias from 1 to 0 over this many steps
# trainability=pretrained_encoder: load the encoder src/pretrain_encoder.py cached for these settings
# (pretrained first when the cache has none)
encoder_pretraining: null

optim:
  lr: 2.0e-3
  weight_decay: 1.0e-5
  pos_weight: 2.13         # BCE positive weight (from Lift-Splat)
  encoder_lr_scale: null   # the image encoder's learning rate = lr x this (a pretrained encoder: < 1); null: lr
scheduler:
  name: cosine             # constant (paper) | step (official code: StepLR 20 epochs, 0.1) | cosine (to 0 at the last step)
                           # | hold_cosine (constant for hold_fraction of the steps, then cosine to 0) | one_cycle
  warmup_steps: 100
  hold_fraction: null      # hold_cosine: the share of the steps at the full learning rate (required there)
  one_cycle: null          # one_cycle (CVT, Simple-BEV): torch's OneCycleLR to optim.lr, {pct_start, div_factor,
                           # final_div_factor, anneal_strategy} (required there; warmup_steps does not apply)
  step_size_epochs: 20
  gamma: 0.1

metrics:
  distance_bands: [[0, 10], [10, 20], [20, 36]]   # metres from the ego origin

callbacks:                 # each `_target_` node is built with Hydra's instantiate (lara.training.callbacks)
  bev_examples:            # a cameras + GT + prediction picture every n validations (W&B, else a PNG)
    _target_: lara.training.callbacks.BevExampleImages
    every_n_val: 2
  best_summary:            # the best validation's metrics as `best/...` in the W&B summary
    _target_: lara.training.callbacks.BestValSummary
  learning_rate:           # the LR every step; left out when there is no logger (logger=none)
    _target_: lightning.pytorch.callbacks.LearningRateMonitor
    logging_interval: step
  extra: {}                # name: {_target_: ..., ...}: more Lightning callbacks, e.g.
                           # +callbacks.extra.stop._target_=lightning.pytorch.callbacks.EarlyStopping
                           # +callbacks.extra.stop.monitor=val/iou +callbacks.extra.stop.mode=max

hydra:
  callbacks:
    output_dir_check:    # an unwritable output dir is named in one line
      _target_: lara.config_checks.OutputDirCheck
  run:
    dir: outputs/${now:%Y-%m-%d}/${now:%H-%M-%S_%f}
  sweep:
    dir: multirun/${oc.select:sweep_name,adhoc}/${now:%Y-%m-%d_%H-%M-%S_%f}
    subdir: ${hydra:job.override_dirname}
  job:
    config:
      override_dirname:
        # Keys that do not change a point's result stay out of its dir name, so re-running a sweep
        # with another logger or without progress bars still finds (and skips) its finished points.
        exclude_keys: [sweep, launcher, hydra.sweep.dir, data.dataroot, logger, logger.mode,
                       trainer.enable_progress_bar, hydra.launcher.partition, resume_finished, memory_limit_gib,
                       reuse_runs_from, malloc]
  job_logging:
    root:
      level: INFO
