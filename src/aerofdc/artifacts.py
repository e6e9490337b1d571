"""Every path a stage reads or writes, spelt once (dvc.yaml, the one other place, lists the same).

`Artifacts.of(cfg)` roots them at the config's `paths` section (data/, models/, reports/ by
default; tests and `make ablate` point them elsewhere). The `require_*` helpers read what an
earlier stage wrote and name that stage when it is missing.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from aerofdc.errors import InputError

# the report files of a stage, by part (Artifacts.report): the evaluate stage's beside
# best_model.json, confusion/ and predictions/; the gradcam stage's beside its figures' folder
REPORTS: dict[str, dict[str, str]] = {}
# what finetune writes in a fold's directory, by part (Artifacts.fold_file)
FOLD_FILES = {
    "checkpoint": "last.ckpt",  # Lightning's, with the history and the fingerprint
    "history": "history.csv",
    "model": "model.pt",
    "summary": "summary.json",
    "curves": "curves.png",
}
REPORTS["stack"] = {"examples": "sdi_examples.png", "classes": "sdi_classes.csv"}
REPORTS["inject"] = {"figure": "injection.png"}
REPORTS["folds"] = {"summary": "folds.csv"}
REPORTS["compare"] = {
    "table4": "augment_comparison.csv",
    "markdown": "augment_comparison.md",
    "pick": "augment_pick.json",  # what prune reads (Artifacts.require_picked_method)
    "curves": "finetune_curves.png",
}
REPORTS["spread"] = {"table": "spread.csv", "markdown": "spread.md"}
# make fidelity (aerofdc.studies.fidelity): how well a tuning trial ranks the pruning ratios
REPORTS["fidelity"] = {
    "table": "prune/fidelity.csv",
    "points": "prune/fidelity_points.csv",
    "figure": "prune/fidelity.png",
    "patience": "prune/patience.csv",
}
REPORTS["generalize"] = {
    "markdown": "generalization.md",
    "splits": "generalization.csv",
    "fresh": "generalization_fresh.csv",
    "detector": "generalization_detector.csv",
    "clean": "generalization_clean.csv",
    "unseen": "generalization_unseen.csv",
    "metrics": "generalization_metrics.json",
}
REPORTS["evaluate"] = {
    "table5": "pruning.csv",
    "markdown": "pruning.md",
    "folds": "pruning_folds.csv",
    "per_class": "per_class.csv",
    "metrics": "metrics.json",
    "feature_maps": "feature_maps.png",
    # every criterion's Pareto front of its Optuna trials (aerofdc.report.pareto)
    "pareto": "prune/pareto.csv",
    "pareto_figure": "prune/pareto.png",
}
REPORTS["gradcam"] = {
    "scores": "gradcam_scores.csv",
    "markdown": "gradcam_scores.md",
    "sensors": "gradcam_sensors.csv",
    "metrics": "gradcam_metrics.json",
}


@dataclass(frozen=True)
class Artifacts:
    data: Path
    models: Path
    reports: Path

    @classmethod
    def of(cls, cfg: Any) -> Artifacts:
        """The artifacts of a Config (anything with `paths.data`, `.models`, `.reports`)."""
        return cls(Path(cfg.paths.data), Path(cfg.paths.models), Path(cfg.paths.reports))

    @classmethod
    def default(cls) -> Artifacts:
        """What `make run` writes, seen from the repository root (the schema's `paths`)."""
        return cls(Path("data"), Path("models"), Path("reports"))

    # data stages: simulate -> inject -> stack -> augment, folds
    @property
    def flights(self) -> Path:
        return self.data / "flights"

    @property
    def flight_figures(self) -> Path:
        """simulate's figures: one trace per flight."""
        return self.reports / "flights"

    @property
    def injected(self) -> Path:
        return self.data / "injected"

    @property
    def sdi(self) -> Path:
        return self.data / "sdi"

    @property
    def folds_dir(self) -> Path:
        return self.data / "folds"

    @property
    def folds(self) -> Path:
        return self.folds_dir / "folds.parquet"

    @property
    def index_maps(self) -> Path:
        return self.data / "augment"

    def index_map(self, method: str) -> Path:
        return self.index_maps / f"{method}.npy"

    def augment_report(self, method: str, suffix: str) -> Path:
        """augment's check of a method's map (`.json`) and its figure (`.png`)."""
        return self.reports / "augment" / f"{method}{suffix}"

    @property
    def generalize(self) -> Path:
        return self.data / "generalize"

    @property
    def generalize_splits(self) -> Path:
        """The generalize stage's splits, in the folds table's format."""
        return self.generalize / "splits.parquet"

    # nets: finetune -> compare -> prune -> evaluate
    def finetuned(self, method: str, fold: int) -> Path:
        """A fine-tuned fold's directory (last.ckpt, history.csv, model.pt, summary.json)."""
        return self.models / "finetune" / method / f"fold{fold}"

    def fold_file(self, method: str, fold: int, part: str) -> Path:
        """A file of a fine-tuned fold's directory, by its part (FOLD_FILES)."""
        return self.finetuned(method, fold) / FOLD_FILES[part]

    def pruned(self, criterion: str) -> Path:
        return self.models / "pruned" / criterion

    def pruned_model(self, criterion: str, fold: int, net: str = "budget") -> Path:
        """A pruned, re-trained model file: the `budget` net (fold<k>.pt) or the `near` one
        (near_fold<k>.pt) of `criterion` x `fold` (config.PRUNED_NETS)."""
        return self.pruned(criterion) / f"{'' if net == 'budget' else net + '_'}fold{fold}.pt"

    def tuning(self, criterion: str, suffix: str) -> Path:
        """prune's Optuna trials of a criterion (`.csv`) and their figure (`.png`)."""
        return self.reports / "prune" / f"{criterion}_tuning{suffix}"

    def pruned_summary(self, criterion: str) -> Path:
        """What prune wrote of a criterion: ratio, budget, each fold's parameters and scores."""
        return self.pruned(criterion) / "summary.json"

    @property
    def curves_dir(self) -> Path:
        return self.reports / "curves"

    def curves(self, method: str, fold: int) -> Path:
        """A fine-tuned fold's per-epoch history, copied there by compare for `dvc plots`."""
        return self.curves_dir / f"{method}_fold{fold}.csv"

    @property
    def augment_pick(self) -> Path:
        return self.report("compare", "pick")

    @property
    def predictions_dir(self) -> Path:
        return self.reports / "predictions"

    def predictions(self, net: str) -> Path:
        """`actual,predicted` class names per first-fold test window of one net (`unpruned` or a
        criterion): evaluate's data for DVC's confusion template."""
        return self.predictions_dir / f"{net}.csv"

    @property
    def best_model(self) -> Path:
        return self.reports / "best_model.json"

    @property
    def confusion_dir(self) -> Path:
        return self.reports / "confusion"

    def confusion(self, net: str) -> Path:
        """The confusion matrix of one net (`unpruned` or a criterion) on the first fold."""
        return self.confusion_dir / f"{net}.png"

    def report(self, stage: str, part: str) -> Path:
        """A report file of `stage`, by its part (REPORTS)."""
        return self.reports / REPORTS[stage][part]

    def reports_of(self, stage: str) -> list[Path]:
        """Every report file of `stage` (REPORTS), in its order."""
        return [self.report(stage, part) for part in REPORTS[stage]]

    @property
    def spread_dir(self) -> Path:
        """`make spread`'s per-seed reports (aerofdc.report.spread reads them)."""
        return self.reports / "spread"

    @property
    def gradcam_dir(self) -> Path:
        """The gradcam stage's figures: one per fault class, and relevance.png."""
        return self.reports / "gradcam"

    def require(self, path: Path, stage: str) -> Path:
        """`path`, or an InputError naming the stage that writes it."""
        if not path.exists():
            raise InputError(f"{path}: missing; run the {stage} stage first")
        return path

    def require_best(self) -> dict[str, Any]:
        """evaluate's pick (best_model.json), its two model files checked to exist."""
        path = self.require(self.best_model, "evaluate")
        best = json.loads(path.read_text())
        for key in ("pruned", "parent"):
            if not best.get(key) or not Path(best[key]).is_file():
                raise InputError(
                    f"{path}: {key}: model file {best.get(key)!r} not found; rerun evaluate"
                )
        return best

    def require_pruned(self, criterion: str, fold: int, net: str = "budget") -> Path:
        """The pruned, re-trained model file of `criterion` x `fold` (pruned_model)."""
        path = self.pruned_model(criterion, fold, net)
        if not path.is_file():
            raise InputError(f"{path}: missing; run prune for {criterion} first")
        return path

    def read_pruned_summary(self, criterion: str) -> dict[str, Any]:
        """prune's summary.json of `criterion` (pruned_summary), read."""
        path = self.pruned_summary(criterion)
        if not path.is_file():
            raise InputError(f"{path}: missing; run prune for {criterion} first")
        return json.loads(path.read_text())

    def require_picked_method(self) -> str:
        """The augmentation method compare picked for pruning."""
        return json.loads(self.require(self.augment_pick, "compare").read_text())["method"]

    def require_parent(self, method: str, fold: int) -> Path:
        """The fine-tuned model file of `method` x `fold`, the parent a pruned net starts from."""
        path = self.fold_file(method, fold, "model")
        if not path.is_file():
            raise InputError(f"{path}: missing; run finetune for {method} fold {fold} first")
        return path
