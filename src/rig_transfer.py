"""Rig transfer: `python src/rig_transfer.py sweep_dir=multirun/<sweep>` evaluates every finished
run of a sweep on changed camera rigs (conf/rig_transfer.yaml) and writes one table.

Output: <sweep_dir>/rig_transfer/ (results.json, rig_transfer.md, .csv, .png; with docs_dir=docs/results
also docs/results/<sweep>_rig_transfer.md); see
lara.evaluation.rig_transfer_runs. Re-running resumes: finished evaluations are not repeated.
"""

import hydra
from omegaconf import DictConfig, OmegaConf


@hydra.main(config_path="../conf", config_name="rig_transfer", version_base="1.3")
def main(cfg: DictConfig):
    from lara.evaluation.rig_changes import parse_conditions
    from lara.evaluation.rig_transfer_runs import write_rig_transfer

    conditions = parse_conditions(OmegaConf.to_container(cfg.conditions, resolve=True))
    result = write_rig_transfer(
        cfg.sweep_dir,
        conditions,
        trainer_cfg=cfg.trainer,
        split=cfg.split,
        checkpoint=cfg.checkpoint,
        noise_seed=cfg.noise_seed,
        progress=cfg.progress,
        min_reference_iou=cfg.min_reference_iou,
    )
    markdown = result["markdown"].read_text()
    print(markdown)
    for kind in ("markdown", "csv", "plot"):
        print(f"{kind}: {result[kind]}")
    if cfg.docs_dir is not None:
        from hydra.core.hydra_config import HydraConfig

        from lara.analysis.docs_page import write_study_page

        page = write_study_page(cfg.docs_dir, cfg.sweep_dir, "rig_transfer", "rig_transfer.py",
                                list(HydraConfig.get().overrides.task), list(result["results"].values()), markdown)
        print(f"docs page: {page}")


if __name__ == "__main__":
    main()
