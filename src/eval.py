"""Evaluate a checkpoint: `python src/eval.py ckpt_path=<file> [data=...] [eval.drop_cameras=[CAM_BACK]] [eval.num_samples=1000]`."""

import hydra
from omegaconf import DictConfig


@hydra.main(config_path="../conf", config_name="eval", version_base="1.3")
def main(cfg: DictConfig):
    from lara.evaluation.evaluate_checkpoint import evaluate

    evaluate(cfg)


if __name__ == "__main__":
    main()
