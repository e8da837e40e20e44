"""Build the nuScenes label cache: `python src/prepare.py data=nuscenes data.dataroot=... data.version=...`."""

import hydra
from omegaconf import DictConfig, OmegaConf


@hydra.main(config_path="../conf", config_name="prepare", version_base="1.3")
def main(cfg: DictConfig):
    if OmegaConf.is_missing(cfg.data, "dataroot"):
        raise SystemExit("data.dataroot is required: python src/prepare.py data=nuscenes data.dataroot=/path/to/nuscenes")
    datamodule = hydra.utils.instantiate(cfg.data)
    report = datamodule.prepare_cache(progress=cfg.progress)
    print(
        f"label cache {report.cache_dir}: {report.samples} keyframes ({report.computed} computed, "
        f"{report.reused} reused), {report.skipped} keyframes skipped for missing LIDAR_TOP or camera data, "
        f"{report.label_bytes / 1e6:.2f} MB of labels, {report.seconds:.1f} s"
    )


if __name__ == "__main__":
    main()
