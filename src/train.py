"""Train LaRa: `python src/train.py [group=option ...] [key=value ...]` (see README)."""

import hydra
from omegaconf import DictConfig

from lara.config_checks import validate_config


@hydra.main(config_path="../conf", config_name="train", version_base="1.3")
def main(cfg: DictConfig):
    validate_config(cfg)  # before the torch imports: a bad size fails in seconds, naming its key
    from lara.training.run import train

    record = train(cfg)
    return record.metric("best.val/iou")  # Hydra sweepers read the return value


if __name__ == "__main__":
    main()
