"""DVC stage `compare`: the paper's Table 4 over every configured method x fold of finetune,
and the method picked for pruning by mean validation accuracy (then lowest STD).

Reads models/finetune/<method>/fold<k>/summary.json. Writes reports/augment_comparison.csv
and .md, reports/augment_pick.json (what prune reads), reports/finetune_curves.png and
reports/curves/<method>_fold<k>.csv (each fold's history.csv, the training curves dvc.yaml
declares as plots: models/ is not git's, and a folder plot there would take the checkpoints
too); logs them to an MLflow run of stage compare.
"""

import json
import logging
import shutil

import mlflow
import pandas as pd

from aerofdc import tracking
from aerofdc.artifacts import Artifacts
from aerofdc.config import Config
from aerofdc.errors import InputError
from aerofdc.io import atomic_dir, write_text
from aerofdc.report import compare
from aerofdc.report.training_figures import plot_method_curves

log = logging.getLogger(__name__)


def run(cfg: Config) -> None:
    summaries, histories = [], {}
    for method in cfg.augment.methods:
        for fold in cfg.folds_to_run():
            path = Artifacts.of(cfg).fold_file(method, fold, "summary")
            if not path.is_file():
                raise InputError(f"{path}: missing; run finetune for {method} fold {fold} first")
            summary = json.loads(path.read_text())
            if summary["splitter"] != cfg.cv.splitter:
                raise InputError(
                    f"{path}: trained on {summary['splitter']} folds, cv.splitter is "
                    f"{cfg.cv.splitter}"
                )
            summaries.append(summary)
            history = Artifacts.of(cfg).fold_file(method, fold, "history")
            histories[(method, fold)] = pd.read_csv(history)
    table = compare.comparison(summaries)
    picked = compare.pick(table)
    s0 = summaries[0]
    header = (
        f"Profile {cfg.profile}: {len(cfg.folds_to_run())} of {cfg.cv.n_folds} folds, "
        f"{s0['epochs']} epochs, "
        f"{cfg.augment.image_size}x{cfg.augment.image_size} images, VGG16 width {cfg.model.width}, "
        f"{s0['weights']} initialisation, {s0['train_windows']} training windows per fold."
    )
    art = Artifacts.of(cfg)
    art.reports.mkdir(parents=True, exist_ok=True)
    table.to_csv(art.report("compare", "table4"), index=False, float_format="%.4f")
    write_text(
        art.report("compare", "markdown"),
        compare.markdown(table, picked, cfg.cv.splitter, header),
    )
    best = table[table.key == picked].iloc[0]
    write_text(
        art.augment_pick,
        json.dumps(
            {
                "method": picked,
                "splitter": cfg.cv.splitter,
                "folds": cfg.folds_to_run(),
                "val_mean": best.val_mean,
                "test_mean": best["mean"],
                "test_std": None if pd.isna(best["std"]) else best["std"],
            },
            indent=2,
        )
        + "\n",
    )
    plot_method_curves(histories, art.report("compare", "curves"))
    with atomic_dir(art.curves_dir) as tmp:
        for method, fold in histories:
            history = art.fold_file(method, fold, "history")
            shutil.copyfile(history, tmp / art.curves(method, fold).name)
    log.info("\n%s", table.drop(columns="key").to_string(index=False, float_format="%.2f"))
    log.info(
        f"picked {picked} (mean val acc {best.val_mean:.2f}%); test macro-F1 "
        f"{best.test_macro_f1:.3f} "
        f"beside a majority-class rate of {best.majority_rate:.1f}%"
    )
    tracking.setup(cfg.tracking.uri, cfg.tracking.experiment)
    with tracking.stage_run(
        "compare", {"profile": cfg.profile, "splitter": cfg.cv.splitter}, {"picked": picked}
    ):
        mlflow.log_metrics(
            {
                "picked_val_mean": best.val_mean,
                "picked_test_mean": best["mean"],
                "picked_test_macro_f1": best.test_macro_f1,
            }
        )
        for path in art.reports_of("compare"):
            mlflow.log_artifact(str(path))
