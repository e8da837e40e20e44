"""The attention study: `python src/attention.py ckpt_path=<file> [split=val num_samples=50 latent=10 head=5]`.

Writes attention.json (the MSE on overlaps) and, per plotted sample, the reprojection and polar
plots into the Hydra output dir; `sweep_dir=multirun/<sweep>` instead studies every finished run
of the sweep and writes <sweep_dir>/attention/attention.md, one MSE table (mean ± std over seeds),
and with docs_dir=docs/results also docs/results/<sweep>_attention.md (command, wall time, machine).
See lara.evaluation.attention_study and docs/attention.md.
"""

import hydra
from omegaconf import DictConfig, OmegaConf


@hydra.main(config_path="../conf", config_name="attention", version_base="1.3")
def main(cfg: DictConfig):
    from hydra.core.hydra_config import HydraConfig

    from lara.evaluation.attention_study import attention_over_sweep, attention_study

    if (cfg.ckpt_path is None) == (cfg.sweep_dir is None):
        raise SystemExit("attention.py: give exactly one of ckpt_path=<file.ckpt> and sweep_dir=<multirun dir> "
                         f"(got ckpt_path={cfg.ckpt_path}, sweep_dir={cfg.sweep_dir})")
    study = dict(
        split=cfg.split,
        num_samples=cfg.num_samples,
        num_plot_samples=cfg.num_plot_samples,
        latent=cfg.latent,
        head=cfg.head,
        bin_deg=cfg.bin_deg,
        batch_size=cfg.batch_size,
        device=cfg.device,
        data=cfg.get("data"),
        grid=cfg.get("grid"),
        data_updates=OmegaConf.to_container(cfg.data_updates, resolve=True),
    )
    if cfg.sweep_dir is not None:
        result = attention_over_sweep(cfg.sweep_dir, checkpoint=cfg.checkpoint, progress=cfg.progress,
                                      untrained=cfg.untrained, learnt_floor=cfg.learnt_floor, **study)
        markdown = result["markdown"].read_text()
        print(markdown)
        print(f"written to {result['markdown']}")
        if cfg.docs_dir is not None:
            from lara.analysis.docs_page import write_study_page

            page = write_study_page(cfg.docs_dir, cfg.sweep_dir, "attention", "attention.py",
                                    list(HydraConfig.get().overrides.task), list(result["results"].values()), markdown)
            print(f"docs page: {page}")
        return
    if cfg.docs_dir is not None:
        raise SystemExit("attention.py: docs_dir= writes the page of a sweep's study: give sweep_dir=, not ckpt_path=")
    out_dir = HydraConfig.get().runtime.output_dir
    record = attention_study(cfg.ckpt_path, out_dir, progress=cfg.progress, **study)
    mse = record["mse_on_overlaps"]
    print(f"MSE on overlaps ({record['input_emb']}, {record['num_samples']} {cfg.split} samples): "
          f"{'undefined (no overlapping cameras)' if mse is None else f'{mse:.4f}'}; "
          f"paper (nuScenes): rays 0.0068, cam_idx_fourier 0.0896")
    print(f"written to {record['output_dir']}")


if __name__ == "__main__":
    main()
