# @package _global_
# The official code's later optimisation (its configs/optimizer/adamW.yaml and
# configs/scheduler/step_lr.yaml): AdamW lr 1e-3, weight decay 1e-5, the learning rate x 0.1 every
# 20 epochs. The paper's, which the paper experiments keep, is AdamW 5e-4 constant, weight decay
# 1e-7. Merged after the experiment: python src/train.py experiment=paper_setting2_vis0 optim_recipe=official_code
optim: {lr: 1.0e-3, weight_decay: 1.0e-5}
scheduler: {name: step, warmup_steps: 0, step_size_epochs: 20, gamma: 0.1}
