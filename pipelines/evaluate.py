"""DVC stage `evaluate`: every fold's unpruned net and each criterion's pruned net on the
fold's test part (accuracy, per-class scores, confusion matrices, parameters, size, MACs,
latency; ONNX runtime latency of the pruned nets), the paper's Table 5, reports/metrics.json
(DVC metrics), and the best pruned net registered in MLflow (aerofdc.evaluate_folds).
"""

from aerofdc import evaluate_folds
from aerofdc.config import Config
from aerofdc.stage import run_stage


def main(cfg: Config) -> None:
    evaluate_folds.run(cfg)


if __name__ == "__main__":
    run_stage("evaluate", main)
