"""The record of a run: what training writes to `metrics.json` and every reader reads back.

One RunRecord per training run (src/train.py), one EvalRecord per evaluation (src/eval.py).
Both are written atomically by global rank zero only. RunRecord.read() also reads the records
of older versions (missing keys are None) and keeps keys it does not know, so a record written
by a newer version survives a read-and-write by this one.

Status of a run: running (started, or killed before it ended), ok (trained its full schedule),
capped (stopped early by `max_minutes`), interrupted (stopped by SIGTERM, Ctrl-C or the cluster,
with a checkpoint to continue from), failed (with the error).

It imports neither torch nor Lightning (tests/test_layers.py), so the readers of records (reports,
dashboards) start in the time Python takes, not torch's.
"""

from __future__ import annotations

import copy
import datetime as dt
import json
import math
import shutil
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

# The object Lightning sets the process's global rank on (lightning_utilities, a dependency of
# Lightning, imports no torch); it has no rank until Lightning is imported: a reader, one process.
from lightning_utilities.core.rank_zero import rank_zero_only
from omegaconf import DictConfig, OmegaConf

from lara.atomic import write_json
from lara.model_keys import LARA_TARGET, model_target, option_targets, without_lara_keys

STATUSES = ("running", "ok", "capped", "interrupted", "failed")
# Statuses of a run that trained to its end (capped: to its time limit) and has results.
FINISHED = ("ok", "capped")

# conf/train.yaml `callbacks.<name>` -> the class its `_target_` must build (or a subclass). They
# only log, so they are result-neutral; a callback that may change training goes in `callbacks.extra`.
LOGGING_CALLBACKS = {
    "bev_examples": "lara.training.callbacks.BevExampleImages",
    "best_summary": "lara.training.callbacks.BestValSummary",
    "learning_rate": "lightning.pytorch.callbacks.LearningRateMonitor",
}
# Config (and override) keys that cannot change a run's result. They are not part of the config
# that decides whether a finished sweep point is still finished (result_config), and not ablation
# factors of a sweep report (lara.analysis.runs.swept_keys). A key also covers its sub-keys
# (`logger` covers `logger.mode`). conf/train.yaml's override_dirname.exclude_keys is a subset
# (a test keeps it so): the keys kept out of a point's dir name.
RESULT_NEUTRAL_KEYS = (
    "name", "sweep_name", "sweep", "launcher", "hydra", "logger", "trainer.enable_progress_bar",
    "data.cache_dir", "data.dataroot", "data.render_processes", "data.num_workers",
    "resume_finished", "reuse_runs_from", "existing_run", "max_minutes", "memory_limit_gib",
    "malloc",  # where freed blocks go (lara.training.malloc) changes no value
    # Where the pretrained encoder is cached (LARA_CACHE: another machine, another path) and how
    # often its pretraining logs: the two keys outside the checkpoint's cache key.
    "encoder_pretraining.cache_dir", "encoder_pretraining.log_every",
    # The logging callbacks, and the old name of one (RENAMED_KEYS) that records made before it
    # hold. `callbacks.extra` is not neutral: an early stop is not.
    *(f"callbacks.{name}" for name in LOGGING_CALLBACKS), "callbacks.image_every_n_val",
)
# The value a key had before the config held it: a record without it compares equal to that value.
IMPLICIT_VALUES = {
    "trainer._target_": "lightning.Trainer",
    **{f"callbacks.{name}._target_": target for name, target in LOGGING_CALLBACKS.items()},
    "callbacks.learning_rate.logging_interval": "step",
    "test_checkpoint": "best",
    "compile": False,
}
# A key's old name -> its name now. A record made before the rename holds the old name.
RENAMED_KEYS = {"callbacks.image_every_n_val": "callbacks.bev_examples.every_n_val"}
HPARAM_KEYS = (
    "latents.N", "latents.M", "latents.L", "seed", "azimuth_bias.kappa", "latents.init_std",
    "decoder.residual", "data.min_visibility",
)
# Names training logs under and readers (dashboards, reports) look for.
BEST_PREFIX = "best/"  # the W&B summary of the best validation: best/val/iou, ...
IMAGE_KEY = "val/bev_examples"  # a cameras + GT + prediction picture
MASKS_KEY = "val/bev_masks"  # the same prediction as W&B masks


def band_name(lo: float, hi: float) -> str:
    """The IoU of a distance band [lo, hi) metres: iou_0_10m."""
    return f"iou_{lo:g}_{hi:g}m"


CHOICE_GROUPS = ("data", "grid", "encoder", "model", "input_emb", "query", "experiment", "trainer")


def is_result_neutral(key: str) -> bool:
    """True for a key of RESULT_NEUTRAL_KEYS or one below it ("logger.mode")."""
    return any(key == k or key.startswith(k + ".") for k in RESULT_NEUTRAL_KEYS)


def result_config(cfg: DictConfig) -> dict:
    """The run's resolved config as flat dotted keys, without the result-neutral ones."""
    cfg = copy.deepcopy(cfg)
    OmegaConf.set_struct(cfg, False)
    settings, target = model_settings(cfg), model_target(cfg)  # the model node is compared as what it sets itself
    for key in RESULT_NEUTRAL_KEYS + ("model",):  # dropped before resolving: some (cache_dir) need Hydra's runtime
        parent, _, leaf = key.rpartition(".")
        node = OmegaConf.select(cfg, parent) if parent else cfg
        if isinstance(node, DictConfig) and leaf in node.keys():  # `in node` is False for a ??? value
            del node[leaf]
    container = without_lara_keys(OmegaConf.to_container(cfg, resolve=True), target)
    return {**flat_config(container), **settings}


def model_settings(cfg: DictConfig) -> dict:
    """The model node's own values, flat (`model._target_`, `model.depth_bins`, ...), resolved.

    Its arguments that interpolate a user-facing key (all of conf/model/lara.yaml's: `${latents.N}`)
    are left out: that key is compared itself. LaRa's `_target_` is left out too, as every record
    made before the model group had other options implies it.
    """
    model = cfg.get("model") if isinstance(cfg, DictConfig) else None
    if not isinstance(model, DictConfig) or model_target(cfg) == LARA_TARGET:
        return {}
    resolved = OmegaConf.to_container(model, resolve=True)
    return flat_config({"model": {k: v for k, v in resolved.items() if not model._get_node(k)._is_interpolation()}})


def flat_config(container: dict) -> dict:
    """A resolved config (plain containers) as flat dotted keys, as metrics.json holds it."""
    flat = {}

    def walk(prefix: str, value) -> None:
        if isinstance(value, dict):
            for k, v in value.items():
                walk(f"{prefix}.{k}" if prefix else str(k), v)
        else:
            flat[prefix] = value

    walk("", container)
    return json.loads(json.dumps(flat, default=str))


def upgraded(flat: dict) -> dict:
    """A flat config as it reads with today's key names: RENAMED_KEYS renamed, a composite input
    embedding's parts as config nodes (composite_parts), and the keys of IMPLICIT_VALUES it does
    not hold added with their implicit values (records made before them)."""
    renamed = {RENAMED_KEYS.get(k, k): v for k, v in flat.items()}
    names = renamed.get("input_emb.parts")
    if isinstance(names, (list, tuple)):
        prefix = "input_emb.options."
        options = {}
        for key, value in renamed.items():
            if key.startswith(prefix):
                name, _, option = key[len(prefix):].partition(".")
                options.setdefault(name, {})[option] = value
        renamed = {k: v for k, v in renamed.items() if k != "input_emb.parts" and not k.startswith(prefix)}
        renamed.update(flat_config({"input_emb": {"parts": composite_parts(names, options)}}))
    return {**IMPLICIT_VALUES, **renamed}


def composite_parts(names, options: dict | None = None) -> dict:
    """A composite input embedding saved with its parts as names (`parts: [rays, fourier]`,
    `options: {fourier: {num_bands: 4}}`) -> its parts as today's config holds them, each that
    option's class and the options it was given: {rays: {_target_: ...}, fourier: {_target_: ..., num_bands: 4}}."""
    targets = option_targets("input_emb")
    unknown = [n for n in names if n not in targets]
    if unknown:
        raise ValueError(f"input_emb.parts names {unknown}, which are not options of conf/input_emb/ "
                         f"({', '.join(targets)})")
    return {name: {"_target_": targets[name], **dict((options or {}).get(name) or {})} for name in names}


def upgraded_config(cfg: dict) -> dict:
    """A nested config (a checkpoint's `lara_config`) as it reads today: see upgraded() for a flat one."""
    emb = cfg.get("input_emb")
    if not isinstance(emb, dict) or not isinstance(emb.get("parts"), (list, tuple)):
        return cfg
    emb = {k: v for k, v in emb.items() if k != "options"}
    emb["parts"] = composite_parts(cfg["input_emb"]["parts"], cfg["input_emb"].get("options"))
    return {**cfg, "input_emb": emb}


def config_changes(recorded: dict, current: dict) -> list[str]:
    """'key: old -> new' for every result-relevant key whose value differs between two result_config()s.

    Result-neutral keys are ignored on both sides, so a record made when the neutral list was
    shorter still compares equal. A key missing on one side and null on the other is no change:
    options added since are null when off (e.g. latents.logit_scale), so a finished sweep point
    recorded before they existed is still the same config, and so is one missing a key of
    IMPLICIT_VALUES that holds its implicit value, or one holding a key by its old name (RENAMED_KEYS).
    """
    recorded, current = upgraded(recorded), upgraded(current)
    changes = []
    # LaRa's model.<argument>s only interpolate user-facing keys, compared themselves (model_settings);
    # configs written with them (a checkpoint's) compare equal to those without. A baseline's are compared.
    lara = all(c.get("model._target_", LARA_TARGET) == LARA_TARGET for c in (recorded, current))
    for key in sorted(set(recorded) | set(current)):
        if is_result_neutral(key) or (lara and key.startswith("model.")):
            continue
        if recorded.get(key) is None and current.get(key) is None:
            continue
        old = repr(recorded[key]) if key in recorded else "(unset)"
        new = repr(current[key]) if key in current else "(unset)"
        if old != new:
            changes.append(f"{key}: {old} -> {new}")
    return changes


def clean_metrics(d: dict | None) -> dict | None:
    """NaN (no positives in a band) -> None, so metrics.json stays valid JSON."""
    if d is None:
        return None
    return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in d.items()}


def _write(path: Path, data: dict) -> None:
    if getattr(rank_zero_only, "rank", 0) == 0:  # DDP: only global rank 0 touches the run dir
        write_json(path, data)


def _read(path: Path, required: tuple[str, ...]) -> dict:
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"{path}: not valid JSON ({err})") from err
    if not isinstance(data, dict) or any(k not in data for k in required):
        keys = sorted(data) if isinstance(data, dict) else type(data).__name__
        raise ValueError(f"{path}: missing {' or '.join(repr(k) for k in required)} (keys: {keys})")
    return data


# Keys a copied metrics.json adds to the record it copies (kept in RunRecord.extra): where it came from.
RESTORED_KEY = "restored_from"  # restored from a run archive (lara.analysis.run_archive): the archive dir
SHARED_KEY = "shared_from"  # copied from another sweep's identical run (lara.training.shared_runs): its run dir
CURVES_FILE = "metrics.csv"  # a run's curves beside its record (the CSV logger's rows)


def copy_point(source: Path, record: dict, target: Path) -> None:
    """Write `record` as target/metrics.json beside a copy of source's curves: how an archived,
    restored or shared run is copied. The record goes last: a copy cut short leaves no
    metrics.json, so no half point passes for a finished one."""
    target.mkdir(parents=True, exist_ok=True)
    curves = source / CURVES_FILE
    if curves.is_file():
        shutil.copyfile(curves, target / CURVES_FILE)
    write_json(target / "metrics.json", record)


def utc_iso(seconds: float) -> str:
    """A time.time() as UTC ISO 8601 to the second: how a record says when a run started and ended."""
    return dt.datetime.fromtimestamp(seconds, dt.timezone.utc).isoformat(timespec="seconds")


@dataclass
class RunRecord:
    """metrics.json of a training run. Fields are in the file's key order; all but status are optional."""

    status: str = "running"
    error: str | None = None
    overrides: list[str] = field(default_factory=list)  # Hydra task overrides: identify a sweep point
    sweep_name: str | None = None
    choices: dict | None = None  # config group choices (input_emb, query, ...)
    hparams: dict | None = None  # HPARAM_KEYS
    config: dict | None = None  # result_config(): what resume compares before skipping a finished point
    best: dict | None = None  # validation metrics at the best val/iou ("val/iou", "epoch", "step", ...)
    final: dict | None = None  # validation metrics of the end state
    test: dict | None = None  # test metrics of the best checkpoint
    num_params: int | None = None
    train_samples_per_s: float | None = None
    wall_time_s: float | None = None  # the run's, earlier attempts it continued included
    global_step: int | None = 0
    epochs: int | None = 0
    output_dir: str | None = None
    fit_time_s: float | None = None
    checkpoint_best: str | None = None
    checkpoint_last: str | None = None
    checkpoint_tested: str | None = None  # the checkpoint `test` scored (test_checkpoint: best or last)
    stopped_by: str | None = None  # "max_minutes" when the wall-clock cap ended training (status capped)
    previous_run: str | None = None  # where this dir's previous run was set aside (existing_run=rerun)
    continued_from: dict | None = None  # {"checkpoint", "step", "earlier_wall_time_s"}: this run continued an earlier one
    total_batch: int | None = None  # per device x devices x nodes x accumulation, set when the Trainer exists
    batchnorm_samples: int | None = None  # samples a batch-norm layer normalises over per forward (official code: 8)
    recipe_differences: dict | None = None  # keys where the run differs from its experiment alone (None: no experiment)
    # What a same-config re-run needs to be bit-for-bit this run, beside the config: the float sums'
    # order follows the thread count, and the encoder file's bytes differ between machines.
    torch_threads: int | None = None  # torch.get_num_threads() of the process that trained (None: not recorded)
    malloc: str | None = None  # "keep" | "system": the allocator setting the run trained with (lara.training.malloc)
    encoder_weights: dict | None = None  # lara.training.build.encoder_weights_file: {"path", "sha256", ...}
    commit: str | None = None  # the checkout that trained it (lara.paths.git_commit); None: made before it was recorded
    started_at: str | None = None  # this attempt's start and end, UTC ISO 8601 (None: killed, or made before
    ended_at: str | None = None  # they were recorded): a sweep page merges them into the machine's busy time
    extra: dict = field(default_factory=dict)  # keys this version does not know, kept as read

    @property
    def finished(self) -> bool:
        return self.status in FINISHED

    @property
    def seed(self):
        return (self.hparams or {}).get("seed")

    def metric(self, key: str) -> float | None:
        """'best.val/iou' -> the value in the best section (None when the section or key is absent)."""
        section, _, name = key.partition(".")
        values = getattr(self, section, None) if section in _FIELDS else self.extra.get(section)
        value = (values or {}).get(name) if isinstance(values, dict) else None
        return None if value is None else float(value)

    def to_dict(self) -> dict:
        d = asdict(self)
        extra = d.pop("extra")
        return {**d, **{k: v for k, v in extra.items() if k not in d}}

    @classmethod
    def from_dict(cls, data: dict) -> RunRecord:
        known = {k: v for k, v in data.items() if k in _FIELDS}
        return cls(**known, extra={k: v for k, v in data.items() if k not in _FIELDS})

    def write(self, path: Path) -> None:
        _write(path, self.to_dict())

    @classmethod
    def read(cls, path: Path) -> RunRecord:
        """A metrics.json written by training; ValueError naming the file when it is not one."""
        return cls.from_dict(_read(path, ("status", "overrides")))

    @classmethod
    def read_if_any(cls, path: Path) -> RunRecord | None:
        """The record in `path`, or None when there is none (or it cannot be read: a crash mid-write)."""
        try:
            return cls.read(path)
        except (OSError, ValueError):
            return None


_FIELDS = {f.name for f in fields(RunRecord)} - {"extra"}


@dataclass
class EvalRecord:
    """metrics.json of src/eval.py: the split's metrics sit under the split's name ("test": {...})."""

    checkpoint: str
    split: str
    values: dict | None
    status: str = "ok"
    overrides: list[str] = field(default_factory=list)
    drop_cameras: list[str] = field(default_factory=list)
    extrinsic_noise_deg: float = 0.0
    num_samples: int | None = None  # samples of the split evaluated (None: not known, a dataset's fixed split)
    wall_time_s: float | None = None
    output_dir: str | None = None
    # which model was evaluated (lara.eval_checks.checkpoint_identity): the file's hash, the
    # model part of its training config and its group choices
    checkpoint_sha256: str | None = None
    checkpoint_model: dict | None = None
    checkpoint_choices: dict | None = None
    malloc: str | None = None  # "keep" | "system": how this eval's process allocated (lara.training.malloc)
    extra: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {
            "status": self.status, "checkpoint": self.checkpoint, "checkpoint_sha256": self.checkpoint_sha256,
            "checkpoint_model": self.checkpoint_model, "checkpoint_choices": self.checkpoint_choices,
            "split": self.split, "overrides": self.overrides,
            "drop_cameras": self.drop_cameras, "extrinsic_noise_deg": self.extrinsic_noise_deg,
            "num_samples": self.num_samples, self.split: clean_metrics(self.values), "wall_time_s": self.wall_time_s, "output_dir": self.output_dir,
            "malloc": self.malloc, **self.extra,
        }

    @classmethod
    def from_dict(cls, data: dict) -> EvalRecord:
        data = dict(data)
        split = data.pop("split")
        known = {f.name for f in fields(cls)} - {"extra", "values", "split"}
        kwargs = {k: data.pop(k) for k in list(data) if k in known}
        return cls(split=split, values=data.pop(split, None), **kwargs, extra=data)

    def write(self, path: Path) -> None:
        _write(path, self.to_dict())

    @classmethod
    def read(cls, path: Path) -> EvalRecord:
        return cls.from_dict(_read(path, ("checkpoint", "split")))
