"""DVC stage `generalize` (`make generalize`; `make run` stops before it): the same recipe under
random vs grouped folds and leave-one-aircraft-out, beside the prior art's shallow CNN and
gradient boosting, with and without fully covered drift windows, and on fresh flights with the
flight-log detector's measures (aerofdc.generalize).
"""

from aerofdc import generalize
from aerofdc.config import Config
from aerofdc.stage import run_stage


def main(cfg: Config) -> None:
    generalize.run(cfg)


if __name__ == "__main__":
    run_stage("generalize", main)
