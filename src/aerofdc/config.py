"""Configuration: compose conf/ with Hydra and type it against the schema below.

`conf/` is the single source of truth. DVC stages read `params.yaml`, its composition for
the default profile (aerofdc.params, i.e. `make params`). `validate` checks what the schema
alone can tell (unknown keys, types, impossible numbers); the names and limits that belong to
one part of the code (JSBSim models, pilots, augmentation methods, splitters, archs,
optimisers, criteria, the SDI window) are checked by the module that owns them, with `check`,
when a stage that uses them starts, and all of them by `make params`. Either way a bad value
raises `ConfigError` with one line naming the key.

This module imports no other part of aerofdc but its errors: every layer may import it.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import typing
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, cast

from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from aerofdc.errors import ConfigError

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
DEFAULT_PROFILE = "cpu"
PROFILES = ("smoke", "cpu", "paper")
TUNE_OBJECTIVES = ("accuracy", "pareto")

# Field metadata of a runtime-only setting: it changes how fast or where a stage runs, never
# what it computes, so it is kept out of DVC's params (tests/test_dvc_params.py), checkpoint
# fingerprints and Optuna study names alike (`tracked`).
RUNTIME = {"runtime": True}


@dataclass
class Turbulence:
    severity: int = 0  # JSBSim MIL-HDBK-1797 severity, 0 (off) to 7
    wind_20ft_mps: float = 0.0


@dataclass
class Aircraft:
    description: str
    model: str  # a JSBSim model shipped with the jsbsim package
    mass_kg: float
    patches: list[str] = field(default_factory=list)
    recorder_hz: int = 20
    alpha0_deg: float = 3.0
    gains: dict[str, float] = field(default_factory=dict)
    envelope: dict[str, float] = field(default_factory=dict)


@dataclass
class Flight:
    aircraft: str
    condition: str
    pilot: str  # one of aerofdc.sim.pilots.PILOTS
    duration_min: float
    altitude_m: float  # above ground; cruise/hold altitude, band centre or circuit height
    speed_mps: float
    start_agl_m: float | None = None
    start_gamma_deg: float = 0.0
    lat_deg: float = 31.2
    lon_deg: float = 121.5
    turbulence: Turbulence = field(default_factory=Turbulence)
    stick_noise: float = 0.0
    stick_noise_tau_s: float = 0.5
    pilot_lag_s: float = 1.0
    max_bank_deg: float = 25.0
    # autopilot
    change_every_s: list[float] = field(default_factory=lambda: [120.0, 300.0])
    altitude_step_m: float = 300.0
    vs_max_mps: float = 8.0
    # manual
    hold_s: list[float] = field(default_factory=lambda: [5.0, 20.0])
    pitch_amp_deg: float = 4.0
    altitude_band_m: float = 300.0
    # landing/take-off cycles
    downwind_s: float = 60.0
    climb_mps: float = 6.0
    glide_deg: float = 3.0
    go_around_ft: float = 50.0


@dataclass
class Envelope:
    min_agl_m: float = 3.0
    alpha_max_deg: float = 18.0
    bank_max_deg: float = 60.0
    pitch_max_deg: float = 30.0
    speed_min_mps: float = 35.0


@dataclass
class Simulate:
    seed: int = 0
    workers: int = field(default=2, metadata=RUNTIME)  # same data with 1 or 2 (a test)
    control_hz: int = 30
    settle_s: float = 20.0
    envelope: Envelope = field(default_factory=Envelope)


@dataclass
class Inject:
    seed: int = 1
    block_s: float = 60.0
    min_duration_s: float = 10.0


@dataclass
class Sdi:
    # The window is the paper's fixed Delta T = 30 s (aerofdc.data.sdi.WINDOW_S): the SDI's 31
    # columns, the detector and every model file assume it, so it is not a setting.
    stride_s: float = 5.0
    min_fault_s: float = 2.0
    segment_s: float = 300.0


@dataclass
class Augment:
    methods: list[str] = field(default_factory=list)  # names of aerofdc.data.augment.METHODS
    image_size: int = 224  # the paper's VGG16 input


@dataclass
class Model:
    arch: str = "vgg16"  # vgg16 (the paper's) | vgg16_bn (a BatchNorm2d after every conv)
    width: float = 1.0  # channel multiplier of every layer; 1.0 is the paper's VGG16
    dropout: float = 0.5  # of both hidden Linears (torchvision's 0.5)
    weights: str = "imagenet"  # imagenet | random | auto (ImageNet, else random, recorded)
    # The net's input normalisation: ImageNet's RGB mean and std averaged, the grey-level
    # equivalent of what its pretrained weights expect.
    mean: float = 0.449
    std: float = 0.226


@dataclass
class Train:
    optimizer: str = "sgd"  # sgd | adam
    lr: float = 1e-4
    momentum: float = 0.9  # SGD only
    weight_decay: float = 0.0  # SGD's L2; Adam's is decoupled (AdamW)
    scheduler: str = "none"  # none (the paper's constant lr) | onecycle | cosine, stepped per batch
    warmup_fraction: float = 0.0  # share of the steps the lr rises over (onecycle, cosine)
    label_smoothing: float = 0.0
    batch_size: int = 100
    epochs: int = 50
    # training batches per epoch (Lightning's limit_train_batches); None: every batch (the
    # paper's). A cap changes what is learned: a test of the full-width paths on a CPU sets it
    limit_batches: int | None = None
    seed: int = 0
    accelerator: str = field(default="auto", metadata=RUNTIME)  # Lightning's: a GPU if any
    strategy: str = "auto"  # auto | ddp (aerofdc.nets.train.STRATEGIES)
    devices: Any = 1  # per node: a number or "auto" (OmegaConf 2.3 types no int | str)
    num_nodes: int = 1
    precision: str = "32-true"  # Lightning precision, e.g. bf16-mixed on a GPU
    channels_last: bool = False
    threads: int = field(default=0, metadata=RUNTIME)  # torch CPU threads; 0 = one per core
    eval_batch_size: int = field(default=500, metadata=RUNTIME)


@dataclass
class Cv:
    splitter: str = "random"  # random (the paper's) | grouped (whole flight segments)
    n_folds: int = 5
    folds: list[int] = field(default_factory=lambda: [0, 1, 2, 3, 4])  # the folds trained
    fold: int | None = None  # one fold only (a DVC matrix entry or a Hydra sweep)
    seed: int = 0
    val_fraction: float = 0.1  # of each fold's training part, for model selection


@dataclass
class Prune:
    criteria: list[str] = field(default_factory=lambda: ["random", "l1", "l2", "taylor"])
    ratio: float | None = None  # share of channels removed per layer; null: tuned by Optuna
    taylor_batches: int = 10  # training batches the Taylor scores average over
    epochs: int = 10  # fine-tuning after pruning, on the same fold's training part
    lr: float | None = None  # of that fine-tuning (and of the tuning trials); null: train.lr
    min_channels: int = 4  # every pruned layer keeps at least this many channels


@dataclass
class Tune:
    trials: int = 20  # complete Optuna trials per criterion (a rerun adds only the missing ones)
    startup_trials: int = 10  # random trials before TPE models the objective (Optuna's default)
    epochs: int = 2  # fine-tuning per trial before it is scored on fold 0's validation part
    train_fraction: float = 1.0  # share of fold 0's training windows a trial fine-tunes on
    ratio_min: float = 0.80
    ratio_max: float = 0.97
    # parameter budget as a share of the unpruned net: the paper's 1,387,333 of 134,300,362
    param_budget_fraction: float = 0.01033
    objective: str = "accuracy"  # accuracy (under the budget) | pareto (accuracy vs latency)
    # a PostgreSQL URL shares one study among workers
    storage: str = field(default="sqlite:///optuna.db", metadata=RUNTIME)
    seed: int = 0
    # 0: the prune stage's own worker (tunes, waits for the other workers' trials, prunes);
    # 1, 2, ...: an extra worker on the same study that only runs trials (its own random draws)
    worker: int = field(default=0, metadata=RUNTIME)


@dataclass
class Evaluate:
    latency_runs: int = 50  # timed forward passes per measurement (batch 1); the median is kept
    latency_warmup: int = 10
    latency_sizes: list[int] = field(default_factory=lambda: [224])  # besides the trained size
    onnx: bool = True  # also time the pruned net exported to ONNX in onnxruntime
    threads: int = 0  # torch CPU threads for latency; 0 = one per core
    registered_model: str = "aerofdc-vgg16-fdc"
    alias: str = "best"


@dataclass
class Gradcam:
    # 1-based conv positions (paper Fig. 8)
    layers: list[int] = field(default_factory=lambda: [1, 2, 6, 10, 13])
    method: str = "gradcam"  # gradcam | gradcam++
    windows_per_class: int = 20  # fold-0 test windows explained per fault class
    target: str = "label"  # label (explain the true class) | predicted
    seed: int = 0  # which windows of each class are drawn


@dataclass
class Generalize:
    models: list[str] = field(default_factory=lambda: ["vgg16", "shallow_cnn", "boosting"])
    # the VGG16 nets it trains for the grouped and leave-one-aircraft-out splits (None: the
    # finetune stage's train.epochs; the random split's net is finetune's own)
    vgg16_epochs: int | None = None
    shallow_epochs: int = 30  # the shallow-CNN baseline (prior art), Adam
    shallow_lr: float = 1e-3
    fresh_seed: int = (
        1  # turbulence, noise and fault seed of the fresh flights (the pipeline uses 0)
    )
    clean_seed: int = 2  # the fault-free flights' turbulence and noise (for false alarms per hour)
    flight_scale: float = 1.0  # the fresh and fault-free flights fly this share of each duration


@dataclass
class Ablate:
    splitters: list[str] = field(default_factory=lambda: ["random", "grouped"])  # fold 0 of each
    # one JSON file per setting done (a rerun skips those)
    rows: str = field(default="data/ablate/rows", metadata=RUNTIME)


@dataclass
class Tracking:
    uri: str = "sqlite:///mlflow.db"  # MLFLOW_TRACKING_URI in the environment wins
    experiment: str = "aerofdc"
    parent_run: str | None = None  # a run id the stage's (or a sweep's) parent run nests under


@dataclass
class Paths:
    data: str = "data"
    models: str = "models"
    reports: str = "reports"


@dataclass
class Config:
    profile: str
    aircraft: dict[str, Aircraft]
    flights: dict[str, Flight]
    paths: Paths = field(default_factory=Paths, metadata=RUNTIME)  # DVC tracks the files
    simulate: Simulate = field(default_factory=Simulate)
    inject: Inject = field(default_factory=Inject)
    sdi: Sdi = field(default_factory=Sdi)
    augment: Augment = field(default_factory=Augment)
    model: Model = field(default_factory=Model)
    train: Train = field(default_factory=Train)
    cv: Cv = field(default_factory=Cv)
    prune: Prune = field(default_factory=Prune)
    tune: Tune = field(default_factory=Tune)
    evaluate: Evaluate = field(default_factory=Evaluate)
    gradcam: Gradcam = field(default_factory=Gradcam)
    generalize: Generalize = field(default_factory=Generalize)
    ablate: Ablate = field(default_factory=Ablate)
    tracking: Tracking = field(default_factory=Tracking, metadata=RUNTIME)

    def folds_to_run(self) -> list[int]:
        return self.cv.folds if self.cv.fold is None else [self.cv.fold]

    def under(self, folder: str | Path) -> Config:
        """This config with data/, models/ and reports/ under `folder` (a multirun job's own)."""
        root = Path(folder)
        paths = Paths(**{f.name: str(root / f.name) for f in dataclasses.fields(Paths)})
        return dataclasses.replace(self, paths=paths)


def compose(profile: str = DEFAULT_PROFILE, overrides: list[str] | None = None) -> DictConfig:
    """Compose conf/ for a profile, as Hydra would for `python pipelines/X.py profile=...`."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return hydra_compose("config", overrides=[f"profile={profile}", *(overrides or [])])


def params_yaml(profile: str = DEFAULT_PROFILE) -> str:
    """The composition as params.yaml holds it, byte for byte what `dvc exp run` writes with
    DVC's Hydra composition on (.dvc/config; dvc.utils.hydra.compose_and_dump:
    OmegaConf.to_yaml of the resolved composition, no header, no `hydra` keys), so that
    `make params` and DVC write one format and an experiment of the default profile leaves
    params.yaml as committed."""
    return OmegaConf.to_yaml(compose(profile), resolve=True)


def check(ok: bool, key: str, message: str) -> None:
    """Raise ConfigError `key: message` unless `ok` (every config check, here and in the
    modules that own a section)."""
    if not ok:
        raise ConfigError(f"{key}: {message}")


def validate(raw: DictConfig | ListConfig | dict[str, Any]) -> Config:
    """Typed, checked config; raises ConfigError with one line naming the key."""
    if isinstance(raw, ListConfig):  # a YAML list where the sections belong
        raise ConfigError("config: a mapping of sections expected, got a list")
    if isinstance(raw, DictConfig):
        # to_container's stubs allow a list or None; a DictConfig gives a dict
        raw = cast(dict[str, Any], OmegaConf.to_container(raw, resolve=True))
    conf = OmegaConf.create(raw)
    conf.pop("hydra", None)
    try:
        typed = OmegaConf.merge(OmegaConf.structured(Config), conf)
        # to_object's stubs allow any container; a structured Config merge gives a Config
        cfg = cast(Config, OmegaConf.to_object(typed))
    except OmegaConfBaseException as e:
        key = getattr(e, "full_key", None) or "config"
        reason = str(e).splitlines()[0]
        raise ConfigError(f"{key}: {reason}") from None
    check(
        cfg.profile in PROFILES,
        "profile",
        f"unknown profile {cfg.profile!r}; known: {', '.join(PROFILES)}",
    )
    check(len(cfg.flights) > 0, "flights", "no flights configured")
    envelope_names = {f.name for f in dataclasses.fields(Envelope)}
    for name, a in cfg.aircraft.items():
        k = f"aircraft.{name}"
        check(a.mass_kg > 0, f"{k}.mass_kg", f"must be > 0, got {a.mass_kg}")
        for limit in a.envelope:
            check(
                limit in envelope_names,
                f"{k}.envelope.{limit}",
                f"unknown limit; known: {', '.join(sorted(envelope_names))}",
            )
    s = cfg.simulate
    check(s.workers >= 1, "simulate.workers", f"must be >= 1, got {s.workers}")
    check(s.settle_s >= 0, "simulate.settle_s", f"must be >= 0, got {s.settle_s}")
    sdi, inj = cfg.sdi, cfg.inject
    check(sdi.stride_s > 0, "sdi.stride_s", f"must be > 0, got {sdi.stride_s}")
    check(
        0 < inj.min_duration_s < inj.block_s,
        "inject.min_duration_s",
        f"must lie in (0, inject.block_s={inj.block_s}), got {inj.min_duration_s}",
    )
    aug = cfg.augment
    check(len(aug.methods) > 0, "augment.methods", "no augmentation method configured")
    _validate_training(cfg)
    for name, f in cfg.flights.items():
        k = f"flights.{name}"
        check(
            f.aircraft in cfg.aircraft,
            f"{k}.aircraft",
            f"unknown aircraft {f.aircraft!r}; known: {', '.join(cfg.aircraft)}",
        )
        check(f.duration_min > 0, f"{k}.duration_min", f"must be > 0, got {f.duration_min}")
        check(f.speed_mps > 0, f"{k}.speed_mps", f"must be > 0, got {f.speed_mps}")
        check(
            0 <= f.turbulence.severity <= 7,
            f"{k}.turbulence.severity",
            f"must lie in 0..7, got {f.turbulence.severity}",
        )
        seconds = f.duration_min * 60
        check(
            inj.block_s <= seconds,
            "inject.block_s",
            f"{inj.block_s} s is longer than flight {name} ({seconds:.0f} s)",
        )
    return cfg


def _validate_training(cfg: Config) -> None:
    m, t, cv = cfg.model, cfg.train, cfg.cv
    check(0 <= m.dropout < 1, "model.dropout", f"must lie in [0, 1), got {m.dropout}")
    check(
        0 <= t.warmup_fraction < 1,
        "train.warmup_fraction",
        f"must lie in [0, 1), got {t.warmup_fraction}",
    )
    check(
        0 <= t.label_smoothing < 1,
        "train.label_smoothing",
        f"must lie in [0, 1), got {t.label_smoothing}",
    )
    check(t.weight_decay >= 0, "train.weight_decay", f"must be >= 0, got {t.weight_decay}")
    check(0 < m.width <= 1, "model.width", f"must lie in (0, 1], got {m.width}")
    check(m.std > 0, "model.std", f"must be > 0, got {m.std}")
    check(t.lr > 0, "train.lr", f"must be > 0, got {t.lr}")
    for key in ("batch_size", "epochs", "eval_batch_size"):
        check(getattr(t, key) >= 1, f"train.{key}", f"must be >= 1, got {getattr(t, key)}")
    check(t.threads >= 0, "train.threads", f"must be >= 0, got {t.threads}")
    check(
        t.limit_batches is None or t.limit_batches >= 1,
        "train.limit_batches",
        f"must be >= 1 or null, got {t.limit_batches}",
    )
    check(cv.n_folds >= 2, "cv.n_folds", f"must be >= 2, got {cv.n_folds}")
    for k in cfg.folds_to_run():
        check(
            0 <= k < cv.n_folds,
            "cv.fold" if cv.fold is not None else "cv.folds",
            f"fold {k} outside 0..{cv.n_folds - 1}",
        )
    check(len(cfg.folds_to_run()) > 0, "cv.folds", "no fold configured")
    check(0 < cv.val_fraction < 1, "cv.val_fraction", f"must lie in (0, 1), got {cv.val_fraction}")
    p, tu = cfg.prune, cfg.tune
    check(len(p.criteria) > 0, "prune.criteria", "no pruning criterion configured")
    check(
        p.ratio is None or 0 <= p.ratio < 1,
        "prune.ratio",
        f"must lie in [0, 1) or be null, got {p.ratio}",
    )
    for key in ("taylor_batches", "epochs", "min_channels"):
        check(getattr(p, key) >= 1, f"prune.{key}", f"must be >= 1, got {getattr(p, key)}")
    check(p.lr is None or p.lr > 0, "prune.lr", f"must be > 0 or null, got {p.lr}")
    check(
        0 < tu.train_fraction <= 1,
        "tune.train_fraction",
        f"must lie in (0, 1], got {tu.train_fraction}",
    )
    check(tu.trials >= 1, "tune.trials", f"must be >= 1, got {tu.trials}")
    check(1 <= tu.startup_trials, "tune.startup_trials", f"must be >= 1, got {tu.startup_trials}")
    check(tu.epochs >= 1, "tune.epochs", f"must be >= 1, got {tu.epochs}")
    check(tu.worker >= 0, "tune.worker", f"must be >= 0, got {tu.worker}")
    check(
        tu.worker == 0 or p.ratio is None,
        "tune.worker",
        f"worker {tu.worker} only runs tuning trials, but prune.ratio={p.ratio} fixes the ratio",
    )
    check(
        0 <= tu.ratio_min < tu.ratio_max < 1,
        "tune.ratio_min",
        f"need 0 <= tune.ratio_min < tune.ratio_max < 1, got {tu.ratio_min}, {tu.ratio_max}",
    )
    check(
        0 < tu.param_budget_fraction <= 1,
        "tune.param_budget_fraction",
        f"must lie in (0, 1], got {tu.param_budget_fraction}",
    )
    ev = cfg.evaluate
    check(ev.latency_runs >= 1, "evaluate.latency_runs", f"must be >= 1, got {ev.latency_runs}")
    check(
        ev.latency_warmup >= 0, "evaluate.latency_warmup", f"must be >= 0, got {ev.latency_warmup}"
    )
    for size in ev.latency_sizes:
        check(
            size >= 32,
            "evaluate.latency_sizes",
            f"sizes must be >= 32 (VGG16 halves it 5 times), got {size}",
        )
    check(
        tu.objective in TUNE_OBJECTIVES,
        "tune.objective",
        f"unknown {tu.objective!r}; known: {', '.join(TUNE_OBJECTIVES)}",
    )
    ge = cfg.generalize
    check(
        ge.shallow_epochs >= 1,
        "generalize.shallow_epochs",
        f"must be >= 1, got {ge.shallow_epochs}",
    )
    check(
        ge.vgg16_epochs is None or ge.vgg16_epochs >= 1,
        "generalize.vgg16_epochs",
        f"must be null or >= 1, got {ge.vgg16_epochs}",
    )
    check(
        ge.fresh_seed != cfg.simulate.seed,
        "generalize.fresh_seed",
        f"must differ from simulate.seed ({cfg.simulate.seed}): fresh flights need new "
        "turbulence and noise",
    )
    check(
        0 < ge.flight_scale <= 1,
        "generalize.flight_scale",
        f"must lie in (0, 1], got {ge.flight_scale}",
    )
    check(
        len({cfg.simulate.seed, ge.fresh_seed, ge.clean_seed}) == 3,
        "generalize.clean_seed",
        f"must differ from simulate.seed and generalize.fresh_seed, got {ge.clean_seed}",
    )


def as_dict(obj: Any) -> Any:
    """A dataclass config section as plain dicts and lists (for pickling to workers)."""
    # is_dataclass is true of a dataclass type too, which asdict refuses
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return dataclasses.asdict(obj)
    return obj


def tracked(section: Any, *, leaving_out: tuple[str, ...] = ()) -> dict[str, Any]:
    """A config section as plain dicts, without its runtime-only fields (RUNTIME) and those
    `leaving_out` names (never read, so `recorded_reads` does not count them): what a checkpoint
    fingerprint or an Optuna study name may hash."""
    return {
        f.name: as_dict(getattr(section, f.name))
        for f in dataclasses.fields(section)
        if not f.metadata.get("runtime") and f.name not in leaving_out
    }


def _section_types(cls: type) -> dict[str, type]:
    """The fields of a schema dataclass that are themselves schema sections, by name."""
    hints = typing.get_type_hints(cls)
    return {
        f.name: hints[f.name]
        for f in dataclasses.fields(cls)
        if isinstance(hints[f.name], type) and dataclasses.is_dataclass(hints[f.name])
    }


def schema_leaves(cls: type = Config, prefix: str = "", runtime: bool = False) -> dict[str, bool]:
    """Every setting of the schema as a dotted key, and whether it is runtime-only. A mapping
    or list (aircraft, flights, augment.methods) is one setting."""
    sections = _section_types(cls)
    leaves: dict[str, bool] = {}
    for f in dataclasses.fields(cls):
        key, rt = prefix + f.name, runtime or bool(f.metadata.get("runtime"))
        if f.name in sections:
            leaves.update(schema_leaves(sections[f.name], key + ".", rt))
        else:
            leaves[key] = rt
    return leaves


# what pickle and copy look up on an object they are about to read whole
_WHOLE = ("__reduce_ex__", "__getstate__", "__deepcopy__")


@contextlib.contextmanager
def recorded_reads(cfg: Config) -> Iterator[set[str]]:
    """While the block runs, every setting read from `cfg` (an attribute of its sections,
    by any code) is added, as a dotted key, to the set it yields: the evidence DVC's params
    are checked against."""
    prefixes: dict[int, str] = {}  # id of each section object -> its dotted prefix
    classes: set[type] = set()

    def walk(obj: Any, prefix: str) -> None:
        prefixes[id(obj)] = prefix
        classes.add(type(obj))
        for name in _section_types(type(obj)):
            walk(object.__getattribute__(obj, name), f"{prefix}{name}.")

    walk(cfg, "")
    settings = {cls: {f.name for f in dataclasses.fields(cls)} for cls in classes}
    leaves = schema_leaves(type(cfg))
    reads: set[str] = set()

    def getattribute(self: Any, name: str) -> Any:
        value = object.__getattribute__(self, name)
        prefix = prefixes.get(id(self))
        if prefix is None:
            return value
        # a section is not a setting: what is read from it is
        if name in settings[type(self)] and id(value) not in prefixes:
            reads.add(prefix + name)
        elif name in _WHOLE:  # pickled to a worker process or deep-copied: read whole
            reads.update(k for k in leaves if k.startswith(prefix))
        return value

    for cls in classes:
        setattr(cls, "__getattribute__", getattribute)  # noqa: B010 (mypy: a method)
    try:
        yield reads
    finally:
        for cls in classes:
            delattr(cls, "__getattribute__")  # noqa: B043


# A directory where each stage process records the settings it read (tests/test_dvc_params.py)
RECORD_READS = "AEROFDC_RECORD_READS"


@contextlib.contextmanager
def reads_recorded_for(stage: str, cfg: Config) -> Iterator[None]:
    """Record the settings `stage` reads from `cfg` to $AEROFDC_RECORD_READS/<stage>-<pid>.json
    when that variable is set; otherwise do nothing."""
    folder = os.environ.get(RECORD_READS)
    if not folder:
        yield
        return
    with recorded_reads(cfg) as reads:
        yield
    Path(folder).mkdir(parents=True, exist_ok=True)
    (Path(folder) / f"{stage}-{os.getpid()}.json").write_text(json.dumps(sorted(reads)))


def load_params(path: str | Path, overrides: list[str] | None = None) -> Config:
    """params.yaml, with optional dotted `key=value` overrides on top."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such params file (run `make params`)")
    raw = OmegaConf.load(path)
    if not isinstance(raw, DictConfig):  # OmegaConf would fail to merge a list, naming no key
        raise ConfigError(f"{path}: a mapping of sections expected, got a list")
    absent = object()
    for item in overrides or []:
        key, sep, _ = item.partition("=")
        if not sep or OmegaConf.select(raw, key, default=absent) is absent:
            raise ConfigError(f"{key}: not a key of {path} (override {item!r})")
    return validate(OmegaConf.merge(raw, OmegaConf.from_dotlist(list(overrides or []))))
