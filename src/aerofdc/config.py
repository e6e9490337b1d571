"""Configuration: the schema below, and conf/ composed over it by Hydra.

The schema's sections are the one place a setting is written: its type, default, range and
meaning. conf/ holds what changes them: the profiles (conf/profile/), the groups (aircraft,
flights, augmentation methods, pruning criteria) and Hydra's own settings (conf/config.yaml).
Hydra finds the schema as `schema` (hydra_plugins/aerofdc_schema.py). DVC stages read
`params.yaml`, the composition for the default profile (aerofdc.params, i.e. `make params`).
`validate` checks what the schema alone can tell (unknown keys, types, each field's range,
settings that must agree); the names and limits that belong to one part of the code (JSBSim
models, pilots, augmentation methods, splitters, archs, optimisers, criteria, the SDI window)
are checked by the module that owns them, with `check`, when a stage that uses them starts,
and all of them by `make params`. Either way a bad value raises `ConfigError` with one line
naming the key.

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

from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from aerofdc.errors import ConfigError

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
DEFAULT_PROFILE = "cpu"
PROFILES = ("smoke", "cpu", "paper")
TUNE_OBJECTIVES = ("accuracy", "pareto")
BUDGET_NETS = ("accurate", "largest")  # tune.budget_net
# the two pruned nets per criterion the prune stage keeps (issue "Table 5 as a study"): budget,
# the most accurate inside the paper's parameter budget; near, the smallest near the parent's
# accuracy (prune.near_points)
PRUNED_NETS = ("budget", "near")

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


@dataclass(frozen=True)
class Range:
    """The values a number may take: a low and a high bound, each closed or open (either may be
    absent); `null`: None too. A field's range is checked by `validate`, beside the field."""

    low: float | None = None
    high: float | None = None
    open_low: bool = False
    open_high: bool = False
    null: bool = False

    def holds(self, value: Any) -> bool:
        if value is None:
            return self.null
        if self.low is not None and (value <= self.low if self.open_low else value < self.low):
            return False
        return self.high is None or (value < self.high if self.open_high else value <= self.high)

    def says(self) -> str:
        if self.low is not None and self.high is not None:
            left, right = "(" if self.open_low else "[", ")" if self.open_high else "]"
            text = f"must lie in {left}{self.low:g}, {self.high:g}{right}"
        elif self.low is not None:
            text = f"must be {'>' if self.open_low else '>='} {self.low:g}"
        else:
            text = f"must be {'<' if self.open_high else '<='} {self.high:g}"
        return text + (" or null" if self.null else "")


def at_least(low: float, null: bool = False) -> Range:
    return Range(low, null=null)


def above(low: float, null: bool = False) -> Range:
    return Range(low, open_low=True, null=null)


def fraction(open_low: bool = False, open_high: bool = True, null: bool = False) -> Range:
    """A share: [0, 1) unless said otherwise."""
    return Range(0, 1, open_low, open_high, null)


def setting(default: Any = MISSING, *, runtime: bool = False, check: Range | None = None) -> Any:
    """A field of a section with its default (a list or a section is copied for each config),
    `runtime`: it changes how fast or where a stage runs, never what it computes (RUNTIME);
    `check`: the range its value must lie in."""
    metadata: dict[str, Any] = dict(RUNTIME) if runtime else {}
    if check is not None:
        metadata["check"] = check
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata=metadata)
    if isinstance(default, type):  # a section: its own defaults
        return field(default_factory=default, metadata=metadata)
    return field(default=default, metadata=metadata)


# The sections, each setting with its default and what it means: the one place both are written.
# Hydra composes conf/ over them (registered as `schema`, the first entry of conf/config.yaml's
# defaults list); the profiles and groups in conf/ hold only what they change.
@dataclass
class Envelope:
    """Leaving it ends the flight with a message (an aircraft may override a limit)."""

    min_agl_m: float = 3.0
    alpha_max_deg: float = 18.0
    bank_max_deg: float = 60.0
    pitch_max_deg: float = 30.0
    speed_min_mps: float = 35.0


@dataclass
class Simulate:
    seed: int = 0
    # parallel processes, one flight each; the same data with 1 or 2 (a test)
    workers: int = setting(2, runtime=True, check=at_least(1))
    control_hz: int = 30  # pilot update rate; must divide JSBSim's 120 Hz
    # flown before recording starts, so initial transients are not recorded
    settle_s: float = setting(20.0, check=at_least(0))
    envelope: Envelope = setting(Envelope)


@dataclass
class Inject:
    seed: int = 1
    block_s: float = 60.0  # one fault per block of data (paper: every 60 s)
    min_duration_s: float = 10.0  # shortest fault


@dataclass
class Sdi:
    # The window is the paper's fixed Delta T = 30 s (aerofdc.data.sdi.WINDOW_S): the SDI's 31
    # columns, the detector and every model file assume it, so it is not a setting.
    # between window ends; the paper profile's 0.54 s gives ~112k SDIs
    stride_s: float = setting(5.0, check=above(0))
    min_fault_s: float = 2.0  # label rule: a fault counts when present this long in the window
    segment_s: float = 300.0  # flight blocks for leak-free folds


@dataclass
class Augment:
    methods: list[str] = MISSING  # names of aerofdc.data.augment.METHODS (group conf/augment/)
    # VGG16's input; smaller sizes keep the paper's rule (whole copies, padding)
    image_size: int = 224


@dataclass
class Model:
    # vgg16 (the paper's) | vgg16_bn (torchvision's layout with a BatchNorm2d after every conv)
    arch: str = "vgg16"
    # channel multiplier; 1.0 is the paper's VGG16 (134,300,362 parameters)
    width: float = setting(1.0, check=fraction(open_low=True, open_high=False))
    dropout: float = setting(0.5, check=fraction())  # of both hidden Linears (torchvision's)
    weights: str = "imagenet"  # imagenet | random | auto (ImageNet if the file can be had)
    mean: float = 0.449  # input normalisation: ImageNet's RGB mean and std averaged (grey level)
    std: float = setting(0.226, check=above(0))


@dataclass
class Train:
    """The paper's recipe (Section 4.2)."""

    optimizer: str = "sgd"  # sgd | adam
    lr: float = setting(1.0e-4, check=above(0))  # constant
    momentum: float = 0.9
    weight_decay: float = setting(0.0, check=at_least(0))  # SGD: L2; Adam: decoupled (AdamW)
    # none (constant lr) | onecycle | cosine (linear warm-up, then cosine), per step
    scheduler: str = "none"
    # share of the steps the lr rises over (onecycle, cosine)
    warmup_fraction: float = setting(0.0, check=fraction())
    label_smoothing: float = setting(0.0, check=fraction())
    batch_size: int = setting(100, check=at_least(1))
    # no early stopping; the last epoch's net is the one kept
    epochs: int = setting(50, check=at_least(1))
    # training batches per epoch; null: all (the paper's). A cap changes what is learned: for
    # tests of the full-width paths on a CPU (test_paper_profile)
    limit_batches: int | None = setting(None, check=at_least(1, null=True))
    seed: int = 0
    # auto | ddp (Lightning's DDP, one process per device; auto is ddp on more than one)
    strategy: str = "auto"
    # per node: a number, or auto (every GPU); finetune alone trains on more than one.
    # Any: OmegaConf 2.3 types no int | str
    devices: Any = 1
    num_nodes: int = 1  # machines, each with `devices` processes (SLURM: docs/scaling.md)
    # Lightning precision, or auto: bf16-mixed on a GPU with bf16 units, else fp32
    precision: str = "32-true"
    channels_last: bool = False


@dataclass
class Runtime:
    """How fast and where the nets train and score, never what they learn: DVC, checkpoint
    fingerprints and Optuna study names leave it out."""

    accelerator: str = "auto"  # Lightning picks a GPU when there is one
    threads: int = setting(0, check=at_least(0))  # torch CPU threads; 0 = one per core
    eval_batch_size: int = setting(500, check=at_least(1))


@dataclass
class Cv:
    # random (the paper's: shuffled windows) | grouped (whole flight segments)
    splitter: str = "random"
    n_folds: int = setting(5, check=at_least(2))
    # the folds finetune trains (a DVC matrix over augment.methods x cv.folds)
    folds: list[int] = setting([0, 1, 2, 3, 4])
    # set to train one fold only (DVC matrix entries; Hydra sweeps cv.fold=0,1)
    fold: int | None = None
    seed: int = 0
    # of each fold's training part: the validation split for model selection
    val_fraction: float = setting(0.1, check=fraction(open_low=True))


@dataclass
class Prune:
    """Section 4.3: prune the fine-tuned net, then fine-tune it again."""

    criteria: list[str] = MISSING  # group conf/prune/
    # share of channels removed from every conv (and hidden Linear, unless classifier_ratio);
    # null: tuned
    ratio: float | None = setting(None, check=fraction(null=True))
    # share of neurons removed from the two hidden Linear layers instead; null: `ratio` (the
    # paper: one ratio for every layer)
    classifier_ratio: float | None = setting(None, check=fraction(null=True))
    # training batches the Taylor scores (Eq. 17) average over
    taylor_batches: int = setting(10, check=at_least(1))
    # fine-tuning after pruning, on the same fold's training part
    epochs: int = setting(10, check=at_least(1))
    # ...ended once validation accuracy has not risen for this many epochs (Lightning's
    # EarlyStopping; make fidelity's reports/prune/patience.csv replays it); null: every epoch
    patience: int | None = setting(None, check=at_least(1, null=True))
    # lr of that fine-tuning and of the tuning trials; null: train.lr
    lr: float | None = setting(None, check=above(0, null=True))
    # every pruned layer keeps at least this many (binds only in narrow nets)
    min_channels: int = setting(4, check=at_least(1))
    # that fine-tuning learns from the unpruned parent too (knowledge distillation, Hinton et
    # al. 2015): loss (1 - w) cross-entropy + w T^2 KL(parent || net) at temperature T; 0: off.
    # Tuning trials distil with tune.prefix or tune.distill
    distill_weight: float = setting(0.0, check=fraction(open_high=False))
    distill_temperature: float = setting(4.0, check=above(0))
    # the `near` net: the smallest net whose re-training on fold 0 comes within this many points
    # of the parent's validation accuracy, searched by bisection on the ratio between the budget
    # net (the smallest tried) and the net holding near_share of the parent's parameters (the
    # largest), re-training at most near_retrains nets besides the budget net; null: budget only
    near_points: float | None = setting(1.0, check=above(0, null=True))
    near_share: float = setting(0.10, check=fraction(open_low=True, open_high=False))
    near_retrains: int = setting(3, check=at_least(1))


@dataclass
class Tune:
    """Optuna: the pruning ratio, once per criterion, on fold 0's train/val split."""

    trials: int = setting(20, check=at_least(1))
    # random trials before TPE (Optuna's default); fewer than trials, or TPE never starts
    startup_trials: int = setting(10, check=at_least(1))
    # fine-tuning per trial before it is scored on validation data
    epochs: int = setting(2, check=at_least(1))
    # share of fold 0's training windows a trial fine-tunes on (seeded subset)
    train_fraction: float = setting(1.0, check=fraction(open_low=True, open_high=False))
    # a trial distils the parent as prune's re-training does (prune.distill_weight > 0 only)
    distill: bool = False
    # a trial is the start of prune's own re-training of its net, stopped after tune.epochs:
    # prune.epochs' learning-rate schedule, prune's distillation, all the training windows, the
    # stage's fold-0 seed (tune.train_fraction and tune.distill then keep their defaults)
    prefix: bool = False
    # the range of pruning ratios searched (the share kept, 1 - ratio, drawn log-uniformly)
    ratio_min: float = 0.50
    ratio_max: float = 0.97
    # the paper's 1,387,333 of 134,300,362 parameters
    param_budget_fraction: float = setting(0.01033, check=fraction(open_low=True, open_high=False))
    # pareto: validation accuracy up and parameters down, the whole size-accuracy front searched;
    # accuracy: validation accuracy alone, trials over the budget infeasible
    objective: str = "pareto"
    # the trial inside the budget that prune re-trains: accurate, the most accurate (then the
    # smaller); largest, the one with the most parameters (then the more accurate)
    budget_net: str = "accurate"
    # kept outside DVC's outputs; a PostgreSQL URL shares a study
    storage: str = setting("sqlite:///optuna.db", runtime=True)
    seed: int = 0
    # 0: the stage (tunes, waits for the others, prunes); 1, 2, ...: extra workers, trials only
    worker: int = setting(0, runtime=True, check=at_least(0))


@dataclass
class Evaluate:
    # batch-1 forward passes per measurement, after latency_warmup; median kept
    latency_runs: int = setting(50, check=at_least(1))
    latency_warmup: int = setting(10, check=at_least(0))
    # latency also at these input sizes, besides the trained one
    latency_sizes: list[int] = setting([224])
    onnx: bool = True  # also the pruned net in onnxruntime (CPU)
    threads: int = 0  # torch CPU threads for latency; 0 = one per core (stated in the report)
    registered_model: str = "aerofdc-vgg16-fdc"  # MLflow registry name of the best pruned net
    alias: str = "best"
    # which of the best criterion's pruned nets (PRUNED_NETS) is registered, explained and used
    # by `detect`: near (the smallest near the parent's accuracy; budget where prune kept none)
    register: str = "near"


@dataclass
class Gradcam:
    """Grad-CAM of the best pruned net and its unpruned parent (paper Section 5)."""

    # 1-based conv layers (their counterparts in the pruned net)
    layers: list[int] = setting([1, 2, 6, 10, 13])
    method: str = "gradcam"  # gradcam | gradcam++ (pytorch_grad_cam.GradCAMPlusPlus)
    # fold-0 test windows explained and scored per fault class
    windows_per_class: int = setting(20, check=at_least(1))
    target: str = "label"  # the class explained: label (the true fault) | predicted
    seed: int = 0


@dataclass
class Generalize:
    """`make generalize`: random vs grouped vs leave-one-aircraft-out folds, baselines, fresh
    flights."""

    models: list[str] = setting(["vgg16", "shallow_cnn", "boosting"])
    # the grouped and leave-one-aircraft-out VGG16 nets (null: train.epochs)
    vgg16_epochs: int | None = setting(None, check=at_least(1, null=True))
    # the prior art's shallow CNN on the raw 15x31 SDI (2x2 kernels, valid convs)
    shallow_epochs: int = setting(30, check=at_least(1))
    shallow_lr: float = 1.0e-3
    # new turbulence, noise and faults for every flight (simulate.seed is the pipeline's)
    fresh_seed: int = 1
    clean_seed: int = 2  # every flight again without faults: false alarms per flight hour
    # the fresh and fault-free flights fly this share of each flight's duration
    flight_scale: float = setting(1.0, check=fraction(open_low=True, open_high=False))
    # an unseen aircraft's decision rule chosen again on this much of its fault-free flight
    calibrate_minutes: float = setting(60.0, check=above(0))


@dataclass
class Ablate:
    """`make ablate` (aerofdc.studies.ablation): one factor at a time on fold 0."""

    # validation accuracy of fold 0 of each
    splitters: list[str] = setting(["random", "grouped"])
    # one JSON file per setting done; a rerun skips those
    rows: str = setting("data/ablate/rows", runtime=True)


@dataclass
class Tracking:
    uri: str = "sqlite:///mlflow.db"  # MLFLOW_TRACKING_URI in the environment overrides it
    experiment: str = "aerofdc"
    # an MLflow run id the stage's run (or a sweep's parent run) nests under; `make ablate`
    # sets it
    parent_run: str | None = None


@dataclass
class Paths:
    data: str = "data"
    models: str = "models"
    reports: str = "reports"


@dataclass
class Config:
    profile: str = MISSING  # set by the profile file (conf/profile/)
    aircraft: dict[str, Aircraft] = field(default_factory=dict)  # group conf/aircraft/
    flights: dict[str, Flight] = field(default_factory=dict)  # group conf/flights/
    paths: Paths = setting(Paths, runtime=True)  # DVC tracks the files
    simulate: Simulate = setting(Simulate)
    inject: Inject = setting(Inject)
    sdi: Sdi = setting(Sdi)
    augment: Augment = setting(Augment)
    model: Model = setting(Model)
    train: Train = setting(Train)
    runtime: Runtime = setting(Runtime, runtime=True)  # how fast and where nets train, never what
    cv: Cv = setting(Cv)
    prune: Prune = setting(Prune)
    tune: Tune = setting(Tune)
    evaluate: Evaluate = setting(Evaluate)
    gradcam: Gradcam = setting(Gradcam)
    generalize: Generalize = setting(Generalize)
    ablate: Ablate = setting(Ablate)
    tracking: Tracking = setting(Tracking, runtime=True)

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
    _check_ranges(cfg)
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
    inj = cfg.inject
    check(
        0 < inj.min_duration_s < inj.block_s,
        "inject.min_duration_s",
        f"must lie in (0, inject.block_s={inj.block_s}), got {inj.min_duration_s}",
    )
    check(len(cfg.augment.methods) > 0, "augment.methods", "no augmentation method configured")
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


def _check_ranges(section: Any, prefix: str = "") -> None:
    """Every field with a `check` range (`setting`), in `section` and the sections below it."""
    for f in dataclasses.fields(section):
        value = getattr(section, f.name)
        span = f.metadata.get("check")
        if span is not None:
            check(span.holds(value), prefix + f.name, f"{span.says()}, got {value}")
        if dataclasses.is_dataclass(value):
            _check_ranges(value, f"{prefix}{f.name}.")


def _validate_training(cfg: Config) -> None:
    """What no single field's range says: the folds against n_folds, non-empty lists, and
    settings that must agree with each other."""
    cv, p, tu = cfg.cv, cfg.prune, cfg.tune
    for k in cfg.folds_to_run():
        check(
            0 <= k < cv.n_folds,
            "cv.fold" if cv.fold is not None else "cv.folds",
            f"fold {k} outside 0..{cv.n_folds - 1}",
        )
    check(len(cfg.folds_to_run()) > 0, "cv.folds", "no fold configured")
    check(len(p.criteria) > 0, "prune.criteria", "no pruning criterion configured")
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
    for size in cfg.evaluate.latency_sizes:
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
    check(
        tu.budget_net in BUDGET_NETS,
        "tune.budget_net",
        f"unknown {tu.budget_net!r}; known: {', '.join(BUDGET_NETS)}",
    )
    if tu.prefix:  # the start of prune's re-training: its windows, its distillation, its length
        check(tu.train_fraction == 1, "tune.train_fraction", "must be 1 with tune.prefix: true")
        check(not tu.distill, "tune.distill", "with tune.prefix: true the trial distils as prune")
        check(
            tu.epochs <= cfg.prune.epochs,
            "tune.epochs",
            f"with tune.prefix: true, at most prune.epochs ({cfg.prune.epochs})",
        )
    check(
        cfg.prune.near_share > tu.param_budget_fraction,
        "prune.near_share",
        f"{cfg.prune.near_share} is not above tune.param_budget_fraction "
        f"({tu.param_budget_fraction}): the near net's search would hold no net",
    )
    check(
        cfg.evaluate.register in PRUNED_NETS,
        "evaluate.register",
        f"unknown {cfg.evaluate.register!r}; known: {', '.join(PRUNED_NETS)}",
    )
    ge = cfg.generalize
    check(
        ge.fresh_seed != cfg.simulate.seed,
        "generalize.fresh_seed",
        f"must differ from simulate.seed ({cfg.simulate.seed}): fresh flights need new "
        "turbulence and noise",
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
