"""Pretrain the image encoder on SimScenes vehicle masks (and depth): `python src/pretrain_encoder.py [key=value ...]`.

`encoder_pretraining=vehicle_masks_depth`: every training sample, twice the steps, depth as a second target.

Cached: a second call with the same settings finds the checkpoint and trains nothing.
`python src/train.py trainability=pretrained_encoder` loads it (docs/trainability.md).
"""

import hydra
from omegaconf import DictConfig


@hydra.main(config_path="../conf", config_name="pretrain_encoder", version_base="1.3")
def main(cfg: DictConfig):
    from lara.training.pretrain_encoder import pretrain_encoder

    record = pretrain_encoder(cfg.encoder, cfg.encoder_pretraining)
    if record["reused"]:
        took = f" (it took {record['seconds_total']:.0f} s)" if "seconds_total" in record else ""
        print(f"pretrain_encoder: found the cached encoder {record['path']}{took}; nothing to do")
    else:
        depth = f", depth |log error| {record['eval_depth_log_l1']:.3f}" if "eval_depth_log_l1" in record else ""
        print(f"pretrain_encoder: pretrained in {record['seconds_total']:.0f} s on {record['threads']} threads "
              f"(rendering {record['seconds_render']:.0f} s, training {record['seconds_train']:.0f} s), "
              f"mask IoU {record['eval_mask_iou']:.3f}{depth} on {record['eval_images']} held-out images -> {record['path']}")
    return record["path"]


if __name__ == "__main__":
    main()
