"""Checks of a composed train config before anything is built.

validate_config(cfg) looks at every size, count and probability of a train config (the one
src/train.py composes) and raises one ConfigError listing every problem, each as
`key=value: what is allowed`. It imports no torch / Lightning / lara model code, so a refused
config fails in the time Hydra takes to compose it, before the model imports.
OutputDirCheck (a Hydra callback) names an unwritable output dir in one line. What eval is given
is checked in lara.eval_checks; a command-line choice a bundle would overwrite, in
lara.group_choices.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
from pathlib import Path

from hydra.errors import CompactHydraException
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, ListConfig, OmegaConf

from lara.model_keys import LARA_TARGET, model_target
from lara.paths import CONF_DIR
from lara.records import LOGGING_CALLBACKS, RENAMED_KEYS

# Lightning's seed_everything accepts numpy's uint32 seeds only.
MAX_SEED = 2**32 - 1
# The image encoder's output stride: SimScenes renders image sizes that are multiples of it.
ENCODER_STRIDE = 8
# SimScenes images are a nuScenes 900 x 1600 frame resized to width W, top rows cropped.
NUSCENES_IMAGE_HW = (900, 1600)
TASKS = ("vehicle", "drivable")
SCHEDULERS = ("constant", "step", "cosine", "hold_cosine", "one_cycle")
MATMUL_PRECISIONS = ("highest", "high", "medium")
MALLOC_CHOICES = ("auto", "keep", "system")  # lara.training.malloc
_ABSENT = object()


class ConfigError(ValueError, CompactHydraException):
    """A config that cannot make a run; the message lists every problem, one per line.

    Hydra prints a CompactHydraException's message alone, without a traceback.
    """


def show(value) -> str:
    """A value as the user would write it on the command line (strings quoted)."""
    if isinstance(value, (DictConfig, ListConfig)):
        value = OmegaConf.to_container(value, resolve=True)
    if value is None:
        return "null"
    return repr(value) if isinstance(value, str) else str(value)


def is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


class Problems:
    """Collects `key=value: allowed` lines; each check returns the value when it is valid, else None."""

    def __init__(self, cfg: DictConfig):
        self.cfg = cfg
        self.lines: list[str] = []

    def add(self, key: str, value, allowed: str) -> None:
        self.lines.append(f"{key}={show(value)}: {allowed}")

    def get(self, key: str):
        return OmegaConf.select(self.cfg, key, default=_ABSENT)

    def integer(self, key: str, low: int | None = None, high: int | None = None, *, also=(), optional=False,
                why: str = ""):
        """An int in [low, high], or one of `also` (e.g. -1 = unlimited), or None when optional."""
        value = self.get(key)
        if value is _ABSENT or (value is None and optional):
            return None
        if is_int(value) and (value in also or ((low is None or value >= low) and (high is None or value <= high))):
            return value
        rule = "an integer" + (f" >= {low}" if high is None and low is not None else "")
        if low is not None and high is not None:
            rule = f"an integer in [{low}, {high}]"
        extras = [show(a) for a in also] + (["null"] if optional else [])
        self.add(key, value, f"must be {rule}" + (f", or {' or '.join(extras)}" if extras else "") + why)
        return None

    def number(self, key: str, low: float | None = None, *, above: bool = False, high: float | None = None,
               optional=False, why: str = ""):
        """A finite number >= low (> low when `above`) and <= high, or None when optional."""
        value = self.get(key)
        if value is _ABSENT or (value is None and optional):
            return None
        ok = is_number(value) and (low is None or (value > low if above else value >= low)) and (
            high is None or value <= high)
        if ok:
            return float(value)
        parts = [f"{'>' if above else '>='} {low}"] if low is not None else []
        parts += [f"<= {high}"] if high is not None else []
        rule = "a finite number" + (" " + " and ".join(parts) if parts else "")
        self.add(key, value, f"must be {rule}" + (", or null" if optional else "") + why)
        return None

    def boolean(self, key: str) -> None:
        value = self.get(key)
        if value is not _ABSENT and not isinstance(value, bool):
            self.add(key, value, "must be true or false")

    def choice(self, key: str, allowed) -> None:
        value = self.get(key)
        if value is not _ABSENT and value not in allowed:
            self.add(key, value, f"must be one of {', '.join(allowed)}")


def validate_config(cfg: DictConfig) -> None:
    """Raise ConfigError listing every size, count or probability of a train config that cannot make a run."""
    problems = config_problems(cfg)
    if problems:
        raise ConfigError(
            f"{len(problems)} config value{'s' if len(problems) > 1 else ''} cannot make a run "
            "(checked before anything was built):\n  " + "\n  ".join(problems)
        )


def config_problems(cfg: DictConfig) -> list[str]:
    """The `key=value: allowed` lines of validate_config (empty: the config is valid)."""
    p = Problems(cfg)
    missing = _missing_keys(cfg)
    if missing:  # `???` in a config file: the user must give it (data=nuscenes: data.dataroot)
        return [f"{key}=???: must be set on the command line ({key}=<value>)" for key in missing]
    p.integer("seed", 0, MAX_SEED, why=" (numpy / Lightning seeds are uint32)")
    p.number("max_minutes", 0, above=True, optional=True, why=" (null: no time limit)")
    p.boolean("run_test")
    p.boolean("compile")
    p.choice("test_checkpoint", ("best", "last"))
    p.choice("matmul_precision", MATMUL_PRECISIONS)
    p.choice("malloc", MALLOC_CHOICES)
    grid_shape = _check_grid(p)
    _check_derived_keys(p)
    lara = model_target(cfg) == LARA_TARGET  # a baseline checks its own arguments when it is built
    if lara:
        _check_model(p, grid_shape)
    _check_data(p)
    _check_optim(p)
    max_steps = _check_trainer(p)
    warmup = p.integer("scheduler.warmup_steps", 0)
    if warmup is not None and max_steps is not None and max_steps > 0 and warmup > max_steps:
        p.add("scheduler.warmup_steps", warmup, f"must be <= trainer.max_steps={max_steps} (the run would end "
              "inside its warm-up)")
    _check_callbacks(p)
    _check_distance_bands(p)
    _check_cache_dir(p)
    reuse = p.get("reuse_runs_from")
    if reuse is not _ABSENT and reuse is not None and not (
            isinstance(reuse, ListConfig) and all(isinstance(d, str) and d for d in reuse)):
        p.add("reuse_runs_from", reuse, "must be a list of dirs, e.g. [multirun/<sweep>, docs/results/runs/<sweep>] "
              "([]: a sweep point never copies another sweep's run)")
    if lara:  # the estimate counts LaRa's attention scores
        _check_step_memory(p, grid_shape)
    return p.lines


def _missing_keys(cfg: DictConfig) -> list[str]:
    """Dotted keys whose value is the mandatory-value marker `???` (the hydra node is Hydra's own)."""
    missing = []

    def walk(node, prefix: str) -> None:
        for key in node.keys() if isinstance(node, DictConfig) else range(len(node)):
            dotted = f"{prefix}.{key}" if prefix else str(key)
            if dotted == "hydra":
                continue
            if OmegaConf.is_missing(node, key):
                missing.append(dotted)
                continue
            child = node._get_node(key)
            if isinstance(child, (DictConfig, ListConfig)) and not child._is_interpolation() and not child._is_none():
                walk(child, dotted)

    walk(cfg, "")
    return missing


def _check_cache_dir(p: Problems) -> None:
    """data.cache_dir must be a folder that can be made (a file there fails only when the cache is written)."""
    try:
        path = p.get("data.cache_dir")
    except Exception:  # noqa: BLE001 - an interpolation that needs Hydra's runtime (the Python API): not checked here
        return
    if path is _ABSENT or path is None:
        return
    path = Path(str(path)).expanduser().absolute()
    ancestor = nearest_existing(path)
    if not ancestor.is_dir():
        p.add("data.cache_dir", str(path), f"must be a folder, and {ancestor} is a file")


# Bytes of one attention score (fp32), kept twice for the backward pass (logits and probabilities).
SCORE_BYTES = 2 * 4
GIB = 1024**3


def machine_memory_gib() -> float:
    """This machine's physical memory."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / GIB


def attention_score_gib(*, batch: int, cameras: int, image_hw, num_latents: int, layers: int, cross_heads: int,
                        self_heads: int, decoder_heads: int, queries: int) -> float:
    """The attention scores of one training step, as if materialised (the math path of
    scaled_dot_product_attention, which an attention bias or a mask takes on the CPU): an upper
    bound of what the fused kernels hold, and the size that sets the step's time in any case.

    input cross-attention cross_heads x N x tokens, L self-attention layers self_heads x N x N,
    decoder decoder_heads x queries x N; tokens = cameras x (H / 8) x (W / 8).
    """
    tokens = cameras * (image_hw[0] // ENCODER_STRIDE) * (image_hw[1] // ENCODER_STRIDE)
    scores = (cross_heads * num_latents * tokens + layers * self_heads * num_latents**2
              + decoder_heads * queries * num_latents)
    return batch * scores * SCORE_BYTES / GIB


def _check_step_memory(p: Problems, grid_shape) -> None:
    """Refuse sizes whose attention alone cannot fit in memory (a step that would swap for minutes,
    and a SIGTERM that waits for the step to end); memory_limit_gib overrides the machine's size."""
    limit = p.get("memory_limit_gib")
    if limit is _ABSENT or limit is None:
        return
    if limit == "auto":
        limit, source = machine_memory_gib(), "this machine's memory"
    elif is_number(limit) and limit > 0:
        source = "memory_limit_gib"
    else:
        p.add("memory_limit_gib", limit, "must be auto (this machine's memory), a number of GiB > 0, or null (no check)")
        return
    values = {k: p.get(k) for k in ("data.batch_size", "latents.N", "latents.L", "latents.cross_heads",
                                    "latents.self_heads", "decoder.heads", "decoder.query_downsample")}
    size = p.get("data.image_size")
    if grid_shape is None or not all(is_int(v) and v >= 0 for v in values.values()) or not (
            isinstance(size, ListConfig) and len(size) == 2 and all(is_int(v) for v in size)):
        return  # an invalid size is reported by its own check
    cameras = p.get("data.cameras")
    q = max(values["decoder.query_downsample"], 1)
    gib = attention_score_gib(
        batch=values["data.batch_size"], cameras=len(cameras) if isinstance(cameras, ListConfig) else 6,
        image_hw=tuple(size), num_latents=values["latents.N"], layers=values["latents.L"],
        cross_heads=values["latents.cross_heads"], self_heads=values["latents.self_heads"],
        decoder_heads=values["decoder.heads"], queries=(grid_shape[0] // q) * (grid_shape[1] // q))
    if gib > limit:
        p.add("latents.N", values["latents.N"], (
            f"the attention of one training step needs about {gib:,.1f} GiB (scores of the input, self- and "
            f"decoder attention at data.batch_size={values['data.batch_size']}), more than {source} ({limit:,.1f} "
            "GiB): use fewer latents, heads or queries, a smaller batch, or memory_limit_gib=<GiB> / null if "
            "you know the kernels hold less"))


def _check_grid(p: Problems) -> tuple[int, int] | None:
    """The grid's cell counts (X, Y) when its extents and resolution are valid (as lara.geometry.BevGrid)."""
    bounds = {k: p.number(f"grid.{k}") for k in ("x_min", "x_max", "y_min", "y_max")}
    res = p.number("grid.resolution", 0, above=True, why=" (metres per cell)")
    extents = {}
    for axis in ("x", "y"):
        lo, hi = bounds[f"{axis}_min"], bounds[f"{axis}_max"]
        if lo is not None and hi is not None and hi <= lo:
            p.add(f"grid.{axis}_max", hi, f"must be > grid.{axis}_min={lo}")
        elif lo is not None and hi is not None:
            extents[axis] = hi - lo
    if res is None or len(extents) < 2:
        return None
    shape = [(e / res) for e in extents.values()]
    if any(abs(cells - round(cells)) > 1e-6 for cells in shape):
        p.add("grid.resolution", res,
              f"must divide the grid's extents into whole cells (x: {extents['x']} m, y: {extents['y']} m)")
        return None
    return tuple(int(round(cells)) for cells in shape)


def user_key(value) -> str | None:
    """The key an interpolation `${latents.N}` (or `${oc.select:latents.init,normal}`) reads, else None."""
    match = re.fullmatch(r"\$\{(?:oc\.select:)?([\w.]+)(?:,[^}]*)?\}", str(value))
    return match.group(1) if match else None


def shipped_model_args(target) -> dict[str, str]:
    """For the model config file of `target` in conf/model/: argument -> the user-facing key it reads."""
    for path in sorted((CONF_DIR / "model").glob("*.yaml")):
        raw = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
        if raw.get("_target_") == target:
            return {arg: key for arg, value in raw.items() if arg != "_target_" and (key := user_key(value))}
    return {}


def _check_derived_keys(p: Problems) -> None:
    """model.<argument> of a shipped model config is derived from a user-facing key (latents.N ->
    model.num_latents): set there, the model would be built with one value while the run's name, tags,
    record and checks read the other, so it is refused, naming the key to set."""
    model = p.get("model")
    if not isinstance(model, DictConfig):
        return
    for arg, key in shipped_model_args(model.get("_target_")).items():
        if arg in model and not model._get_node(arg)._is_interpolation():
            p.add(f"model.{arg}", model[arg], f"is derived from {key}: set {key}={show(model[arg])} instead "
                  "(the run's name, tags and metrics.json read that key)")


def _check_model(p: Problems, grid_shape) -> None:
    p.integer("embed_dim", 1, why=" (MLP_ray width)")
    p.integer("latents.N", 1, why=" (number of latents)")
    width = p.integer("latents.M", 1, why=" (latent width)")
    p.integer("latents.L", 0, why=" (self-attention layers)")
    for key in ("latents.cross_heads", "latents.self_heads"):
        heads = p.integer(key, 1)
        if heads is not None and width is not None and width % heads:
            p.add(key, heads, f"must divide latents.M={width} (each head gets M / heads channels)")
    p.number("latents.init_std", 0)
    p.number("latents.mlp_ratio", 0, above=True)
    query_dim = p.integer("decoder.query_dim", 1, why=" (MLP_bev width)")
    heads = p.integer("decoder.heads", 1)
    if heads is not None and query_dim is not None and query_dim % heads:
        p.add("decoder.heads", heads, f"must divide decoder.query_dim={query_dim} (each head gets query_dim / heads "
              "channels)")
    q = p.integer("decoder.query_downsample", 1)
    if q is not None and grid_shape is not None and (grid_shape[0] % q or grid_shape[1] % q):
        p.add("decoder.query_downsample", q, f"must divide the grid's {grid_shape[0]} x {grid_shape[1]} cells")
    p.integer("decoder.bev_cnn_width", 1)
    prior = p.number("decoder.output_prior", 0, above=True, optional=True, why=" (a probability; null: bias 0)")
    if prior is not None and prior >= 1:
        p.add("decoder.output_prior", prior, "must be a probability in (0, 1), or null")
    p.boolean("decoder.residual")
    for key in ("latents.logit_scale", "decoder.logit_scale"):
        p.number(key, 0, above=True, optional=True, why=" (null: off)")
    p.number("azimuth_bias.kappa")
    p.boolean("azimuth_bias.learned")
    p.integer("azimuth_bias.fade_steps", 0, why=" (0: no fade)")
    p.integer("encoder.out_channels", 1)
    # Embedding sizes, where the chosen embedding has them (a composite's in each of its parts).
    parts = p.get("input_emb.parts")
    if parts is not _ABSENT and not isinstance(parts, DictConfig):
        p.add("input_emb.parts", parts, "must map each part's name to its config, e.g. "
              "+input_emb@input_emb.parts.rays=rays (conf/input_emb/cam_idx_fourier.yaml)")
    old_options = p.get("input_emb.options")  # how a composite took its parts' options before
    if old_options is not _ABSENT:
        p.add("input_emb.options", old_options, "a part's options are its own keys now: set "
              "input_emb.parts.<name>.<key>, e.g. input_emb.parts.fourier.num_bands")
    nodes = ["input_emb", "query"] + ([f"input_emb.parts.{k}" for k in parts] if isinstance(parts, DictConfig) else [])
    for node in nodes:
        p.integer(f"{node}.num_bands", 0)
        p.number(f"{node}.max_freq", 0, above=True, optional=True, why=" (null: the Nyquist frequency)")
        p.integer(f"{node}.num_depths", 1)
        p.integer(f"{node}.dim", 1)
        low = p.number(f"{node}.depth_min", 0, above=True)
        high = p.number(f"{node}.depth_max")
        if low is not None and high is not None and high <= low:
            p.add(f"{node}.depth_max", high, f"must be > {node}.depth_min={low}")


def _check_data(p: Problems) -> None:
    simscenes = str(p.get("data._target_")).endswith("SimScenesDataModule")
    tasks = p.get("data.tasks")
    if tasks is not _ABSENT and (not isinstance(tasks, ListConfig) or not tasks or any(t not in TASKS for t in tasks)
                                 or len(set(tasks)) != len(tasks)):
        p.add("data.tasks", tasks, f"must be a non-empty list of distinct tasks from {list(TASKS)}")
    size = p.get("data.image_size")
    if size is not _ABSENT:
        hw = list(size) if isinstance(size, ListConfig) else None
        if hw is None or len(hw) != 2 or not all(is_int(v) and v > 0 for v in hw):
            p.add("data.image_size", size, "must be [H, W], two integers >= 1")
        elif simscenes and any(v % ENCODER_STRIDE for v in hw):
            p.add("data.image_size", size, f"must be multiples of the encoder stride {ENCODER_STRIDE} for SimScenes")
        elif simscenes and hw[0] > round(NUSCENES_IMAGE_HW[0] * hw[1] / NUSCENES_IMAGE_HW[1]):
            p.add("data.image_size", size, f"H must be <= {round(NUSCENES_IMAGE_HW[0] * hw[1] / NUSCENES_IMAGE_HW[1])} "
                  f"for W={hw[1]} (a {NUSCENES_IMAGE_HW[0]} x {NUSCENES_IMAGE_HW[1]} frame resized to width W)")
    batch = p.integer("data.batch_size", 1)
    p.integer("data.val_batch_size", 1, optional=True, why=" (null: data.batch_size)")
    p.integer("data.num_workers", 0)
    p.integer("data.render_processes", 1, optional=True, why=" (null: every core)")
    p.integer("data.min_visibility", 1, 4, why=" (a nuScenes visibility token)")
    p.integer("data.seed", 0, MAX_SEED)
    p.number("data.jitter_rotation_deg", 0)
    p.number("data.jitter_translation_cm", 0)
    train = p.integer("data.num_train", 1)
    if train is not None and batch is not None and train < batch:
        p.add("data.num_train", train, f"must be >= data.batch_size={batch} (the last incomplete training batch "
              "is dropped, so no step would run)")
    p.integer("data.num_val", 1, why=" (without validation no best checkpoint is chosen and nothing is tested)")
    test = p.integer("data.num_test", 0)
    if test == 0 and p.get("run_test") is True:
        p.add("data.num_test", test, "must be >= 1 when run_test=true (or set run_test=false)")


def _check_optim(p: Problems) -> None:
    p.number("optim.lr", 0, above=True)
    p.number("optim.weight_decay", 0)
    p.number("optim.pos_weight", 0, above=True, why=" (BCE weight of the positive cells)")
    p.number("optim.encoder_lr_scale", 0, optional=True, why=" (the encoder's learning rate = optim.lr x this)")
    hold = p.number("scheduler.hold_fraction", 0, high=1.0, optional=True,
                    why=" (hold_cosine: the share of steps at the full rate)")
    if hold is None and p.get("scheduler.name") == "hold_cosine" and p.get("scheduler.hold_fraction") is None:
        p.add("scheduler.hold_fraction", None, "must be set with scheduler.name=hold_cosine (a share in [0, 1])")
    p.choice("scheduler.name", SCHEDULERS)
    cycle = p.get("scheduler.one_cycle")
    if p.get("scheduler.name") == "one_cycle" and not isinstance(cycle, DictConfig):
        p.add("scheduler.one_cycle", cycle, "must be set with scheduler.name=one_cycle: {pct_start, div_factor, "
              "final_div_factor, anneal_strategy} of torch's OneCycleLR")
    elif isinstance(cycle, DictConfig):
        p.number("scheduler.one_cycle.pct_start", 0, above=True, high=1.0)
        p.number("scheduler.one_cycle.div_factor", 0, above=True)
        p.number("scheduler.one_cycle.final_div_factor", 0, above=True)
        p.choice("scheduler.one_cycle.anneal_strategy", ("cos", "linear"))
    p.integer("scheduler.step_size_epochs", 1)
    p.number("scheduler.gamma", 0, above=True, high=1.0, why=" (the step scheduler's decay factor)")


def _check_trainer(p: Problems) -> int | None:
    """Checks the trainer's counts; returns trainer.max_steps when valid."""
    max_steps = p.integer("trainer.max_steps", 1, also=(-1,), why=" (-1: bounded by max_epochs)")
    max_epochs = p.integer("trainer.max_epochs", 1, also=(-1,), optional=True)
    unbounded_epochs = max_epochs == -1 or (max_epochs is None and p.get("trainer.max_epochs") is None)
    if max_steps == -1 and unbounded_epochs and not p.get("max_minutes"):
        # Lightning would train 1,000 epochs for max_epochs=null (with a warning), forever for -1
        p.add("trainer.max_epochs", p.get("trainer.max_epochs"), "with trainer.max_steps=-1 and no max_minutes "
              "the run has no end: set trainer.max_steps, trainer.max_epochs or max_minutes")
    devices = p.get("trainer.devices")
    if is_int(devices) and devices < 1 and devices != -1:
        p.add("trainer.devices", devices, "must be an integer >= 1, or -1 (every device), or a list of ids")
    p.integer("trainer.log_every_n_steps", 1)
    p.integer("trainer.check_val_every_n_epoch", 1, optional=True)
    p.integer("trainer.num_sanity_val_steps", 0, also=(-1,))
    p.number("trainer.gradient_clip_val", 0, optional=True, why=" (null: no clipping)")
    for key in ("trainer.limit_train_batches", "trainer.limit_val_batches", "trainer.limit_test_batches",
                "trainer.val_check_interval"):
        value = p.get(key)
        if value is _ABSENT or value is None:
            continue
        if is_int(value) and value >= 1 or isinstance(value, float) and 0.0 < value <= 1.0:
            continue
        p.add(key, value, "must be an integer >= 1 (batches), a fraction in (0, 1], or null"
              + (" (no validation: no best checkpoint)" if "val" in key else ""))
    return max_steps


def _check_callbacks(p: Problems) -> None:
    nodes = p.get("callbacks")
    if not isinstance(nodes, DictConfig):
        return
    for name in nodes:
        problem = callback_name_problem(name)
        if problem:
            p.add(f"callbacks.{name}", nodes[name], problem)
    p.integer("callbacks.bev_examples.every_n_val", 1)


def callback_name_problem(name: str) -> str | None:
    """What is wrong with `callbacks.<name>`, or None for a logging callback or `extra`."""
    if f"callbacks.{name}" in RENAMED_KEYS:
        return f"renamed: set {RENAMED_KEYS[f'callbacks.{name}']}"
    if name not in LOGGING_CALLBACKS and name != "extra":
        return (f"not a callback of this config (valid: {', '.join(LOGGING_CALLBACKS)}, extra); "
                f"add your own as callbacks.extra.{name}")
    return None


def _check_distance_bands(p: Problems) -> None:
    key = "metrics.distance_bands"
    bands = p.get(key)
    if bands is _ABSENT:
        return
    allowed = "must be a list of [lo, hi] pairs (metres) with 0 <= lo < hi, in increasing order without overlap"
    if not isinstance(bands, ListConfig):
        p.add(key, bands, allowed)
        return
    previous_hi = 0.0
    # The farthest grid corner: a band starting beyond it holds no cell (its IoU would be NaN).
    for i, band in enumerate(bands):
        pair = list(band) if isinstance(band, ListConfig) else None
        if pair is None or len(pair) != 2 or not all(is_number(v) for v in pair) or not 0 <= pair[0] < pair[1]:
            p.add(f"{key}[{i}]", band, allowed)
            return
        if pair[0] < previous_hi:
            p.add(f"{key}[{i}]", band, f"{allowed} (it starts before the previous band ends at {previous_hi})")
            return
        previous_hi = pair[1]


# ----------------------------------------------------------------------------- output dir


def nearest_existing(path: Path) -> Path:
    """The path itself, or its nearest ancestor that exists (a folder to create a path in, or a file in the way)."""
    return next(a for a in (path, *path.parents) if a.exists())


def check_writable_dir(key: str, path) -> None:
    """Raise ConfigError naming `key` and `path` unless the folder can be created and written.

    It tries a scratch folder in the nearest existing ancestor (removed at once): permission bits
    alone do not tell (root passes them; /proc or a read-only mount refuse root too).
    """
    path = Path(str(path)).expanduser().absolute()
    ancestor = nearest_existing(path)
    if not ancestor.is_dir():
        raise ConfigError(f"{key}={path}: cannot create it, {ancestor} is a file")
    try:
        Path(tempfile.mkdtemp(prefix=".lara-write-check-", dir=ancestor)).rmdir()
    except OSError as err:
        raise ConfigError(f"{key}={path}: cannot write in {ancestor} ({err.strerror})") from None


class OutputDirCheck(Callback):
    """Hydra callback (hydra.callbacks in conf/train.yaml, conf/eval.yaml): an output dir that cannot be
    written is named in one line before Hydra tries to create it.

    Hydra turns a callback's exceptions into warnings and goes on, so the error leaves as SystemExit
    (its message printed, exit status 1).
    """

    def on_run_start(self, config: DictConfig, **kwargs) -> None:
        self._check("hydra.run.dir", config.hydra.run.dir)

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        self._check("hydra.sweep.dir", config.hydra.sweep.dir)

    @staticmethod
    def _check(key: str, path) -> None:
        try:
            check_writable_dir(key, path)
        except ConfigError as err:
            raise SystemExit(f"error: {err}") from None
