# The paper's attention study (section 4.4, supplementary "attention consistency across cameras"):
#   python src/attention.py ckpt_path=<file> [split=val num_samples=50 latent=10 head=5]
#   python src/attention.py sweep_dir=multirun/<sweep>     # every finished run: one MSE table
# The model (and, unless you pick `data=` / `grid=` here, the data) come from the checkpoint.
# Writes attention.json (MSE on overlaps) and PNGs per plotted sample; with sweep_dir, one study per
# run under <sweep_dir>/attention/ and attention.md (mean ± std over seeds); see docs/attention.md.
defaults:
  - data: null
  - grid: null
  - _self_

ckpt_path: null            # one checkpoint ...
sweep_dir: null            # ... or every finished run of a sweep (src/train.py -m), one of the two
checkpoint: best           # with sweep_dir: each run's best (by val IoU) or last checkpoint
untrained: true            # with sweep_dir: also study each run's model at step 0 (its seed and config, no training)
learnt_floor: 5.0          # with sweep_dir: the paired comparisons take the runs whose best val IoU (%) reaches this
split: val                 # train | val | test
num_samples: null          # the MSE is averaged over the split's first num_samples (null: all of it)
num_plot_samples: 2        # samples drawn (reprojection and polar plots)
latent: 0                  # the latent (0..latents.N-1) of the reprojection and the single polar plot
head: 0                    # its head (0..latents.cross_heads-1)
bin_deg: 1.0               # width of the common azimuth bins the overlaps are compared on
data_updates: {}           # keys merged into the checkpoint's data config, e.g. {rig: raised}
batch_size: null           # null = the data config's val_batch_size
device: cpu                # cpu | cuda
progress: true
docs_dir: null            # with sweep_dir: also write <docs_dir>/<sweep>_attention.md (e.g. docs/results)

hydra:
  run:
    dir: outputs/attention/${now:%Y-%m-%d}/${now:%H-%M-%S_%f}
