"""No hand-copied number: the result blocks of README.md and docs/*.md are what `make results`
renders from the committed reports/, and the renderer names what is stale or missing."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from aerofdc.artifacts import REPORTS
from aerofdc.pruning.prune import CRITERIA
from aerofdc.report import results

ROOT = Path(__file__).resolve().parents[1]


def test_committed_pages_are_the_generators_output_on_the_committed_reports(capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    code = results.main(["--check"])
    assert code == 0, capsys.readouterr().err + "README.md or docs/ drifted from reports/"


def test_the_readme_shows_the_results_at_a_glance():
    readme = (ROOT / "README.md").read_text()
    for name in ("table4", "table5", "gradcam", "detector", "fault_cases"):
        assert f"<!-- results:{name} -->" in readme


def _outs(stage: dict) -> set[str]:
    paths = set()
    for key in ("outs", "metrics", "plots"):
        for out in stage.get(key, []):
            paths.add(out if isinstance(out, str) else next(iter(out)))
    return paths


def test_the_stage_named_for_each_report_file_writes_it():
    dvc = yaml.safe_load((ROOT / "dvc.yaml").read_text())
    plots = {p if isinstance(p, str) else next(iter(p)) for p in dvc.get("plots", [])}
    for name, stage in results.SOURCES.items():
        if stage == "ablate":  # make ablate's driver, no DVC stage: dvc.yaml plots its file
            assert f"reports/{name}" in plots
        elif stage == "fidelity":  # make fidelity's study, no DVC stage: its files' home
            assert name in REPORTS["fidelity"].values()
        elif stage == "bench-deploy":  # a benchmark's rows: the make target names the file
            assert f"--out reports/{name}" in (ROOT / "Makefile").read_text()
        else:
            assert f"reports/{name}" in _outs(dvc["stages"][stage]), (name, stage)


# ---- the renderer on small files ----

COMPARISON = """method,key,fold 0,mean,std,val_mean,val_std,test_macro_f1,majority_rate
All_Repeat,all_repeat,80.1234,80.1234,,81.0000,,0.8000,24.4966
"""
HEADER = "# Table 4\n\nProfile cpu: 1 of 5 folds, 12 epochs, 32x32 images.\n"
PAGE = "# A page\n\nbefore\n<!-- results:table4 -->\n<!-- /results:table4 -->\nafter\n"


@pytest.fixture
def small(tmp_path):
    reports = tmp_path / "reports"
    reports.mkdir()
    (reports / "augment_comparison.csv").write_text(COMPARISON)
    (reports / "augment_comparison.md").write_text(HEADER)
    (reports / "augment_pick.json").write_text(json.dumps({"method": "all_repeat"}))
    page = tmp_path / "page.md"
    page.write_text(PAGE)
    return reports, page


def run(reports: Path, page: Path, *extra: str) -> int:
    return results.main([str(page), "--reports", str(reports), *extra])


def test_a_block_gets_our_number_the_papers_the_majority_rate_and_the_profile(small, capsys):
    reports, page = small
    assert run(reports, page) == 0
    text = page.read_text()
    row = "| All_Repeat (picked) | 80.12 | 80.12 | – (one fold) | 81.00 | 0.800 | 24.50 | 97.15"
    assert row in text
    assert "*Profile cpu:* 1 of 5 folds, 12 epochs, 32x32 images; one seed." in text
    assert text.startswith("# A page\n\nbefore\n<!-- results:table4 -->\n")
    assert text.endswith("<!-- /results:table4 -->\nafter\n")
    assert "rewrote results:table4" in capsys.readouterr().out
    assert run(reports, page, "--check") == 0  # rendering again changes nothing
    assert run(reports, page) == 0 and page.read_text() == text


def test_check_fails_naming_the_block_when_a_number_changes(small, capsys):
    reports, page = small
    run(reports, page)
    written = page.read_text()
    (reports / "augment_comparison.csv").write_text(COMPARISON.replace("80.1234", "80.5678"))
    capsys.readouterr()
    assert run(reports, page, "--check") == 1
    err = capsys.readouterr().err
    assert f"{page}: stale block(s) results:table4; run `make results`" in err
    assert page.read_text() == written  # --check writes nothing
    assert run(reports, page) == 0 and "80.57" in page.read_text()


def test_a_missing_report_is_one_line_naming_the_file_and_its_stage(small, capsys):
    reports, page = small
    (reports / "augment_comparison.csv").unlink()
    assert run(reports, page) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert f"{reports / 'augment_comparison.csv'}: missing; the compare stage writes it" in err
    assert page.read_text() == PAGE


@pytest.mark.parametrize(
    "name, stage",
    [
        ("generalization_clean.csv", "the generalize stage writes it (make generalize)"),
        ("prune/taylor_tuning.csv", "the prune@taylor stage writes it (make run)"),
    ],
)
def test_the_missing_file_message_names_the_stage(tmp_path, name, stage):
    with pytest.raises(results.InputError, match=stage.replace("(", r"\(").replace(")", r"\)")):
        results.Reports(tmp_path).path(name)


@pytest.mark.parametrize(
    "page, message",
    [
        ("<!-- results:tabel4 -->\n<!-- /results:tabel4 -->\n", "unknown block results:tabel4"),
        ("<!-- results:table4 -->\n", "results:table4: no closing"),
        ("<!-- /results:table4 -->\n", "closes no open block"),
    ],
)
def test_bad_markers_are_one_line(small, capsys, page, message):
    reports, path = small
    path.write_text(page)
    assert run(reports, path) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1


def test_the_fault_case_table_names_every_class(small):
    reports, page = small
    page.write_text("<!-- results:fault_cases -->\n<!-- /results:fault_cases -->\n")
    assert run(reports, page) == 0
    text = page.read_text()
    for case, name in enumerate(results.CLASS_NAMES):
        assert f"| {case} | {name} |" in text


# ---- the spread over seeds (reports/spread.csv, make spread) ----

SPREAD = """table,item,quantity,kind,profile,seeds,n,mean,std,min,max
table4,All_Repeat,test_accuracy_pct,train,{profile},0 1 2,3,81.0,1.5,79.5,82.5
table4,All_Repeat,test_accuracy_pct,simulate,{profile},0/1 3/4,2,78.0,3.0,75.9,80.1
table4,All_Repeat,val_accuracy_pct,train,{profile},0 1 2,3,82.0,1.0,81.0,83.0
"""


def test_table4_states_the_spread_over_seeds_when_it_was_measured(small):
    reports, page = small
    (reports / "spread.csv").write_text(SPREAD.format(profile="cpu"))
    assert run(reports, page) == 0
    text = page.read_text()
    header = "| mean | STD | mean over training seeds | mean over simulation seeds | val mean |"
    assert header in text
    assert "| 80.12 | – (one fold) | 81.00 ± 1.50 | 78.00 ± 3.00 | 81.00 |" in text
    assert (
        "Spread over seeds (`reports/spread.csv`, `make spread`): mean ± sample std over 3 "
        "training seeds (train.seed 0 1 2) and over 2 simulation seeds "
        "(simulate.seed/inject.seed 0/1 3/4)"
    ) in text
    assert "not yet measured" not in text


@pytest.mark.parametrize("profile", [None, "smoke"])  # none, or another profile's
def test_without_a_spread_of_the_reports_profile_the_block_says_it_is_not_measured(small, profile):
    reports, page = small
    if profile:
        (reports / "spread.csv").write_text(SPREAD.format(profile=profile))
    assert run(reports, page) == 0
    text = page.read_text()
    assert "Spread over seeds: not yet measured (`make spread`)" in text
    assert "over training seeds" not in text


def test_a_spread_whose_seeds_exclude_the_run_shown_is_not_shown():
    import pandas as pd

    sp = pd.DataFrame(
        [
            ["table5", "l1", "parameters", "train", 8_014.0, 11_563.0],
            ["table5", "l1", "accuracy_pct", "train", 82.4, 85.8],
            ["table4", "All_Repeat", "test_accuracy_pct", "train", 83.3, 89.8],
        ],
        columns=["table", "item", "quantity", "kind", "min", "max"],
    )
    inside = {("l1", "parameters"): 11_563.0, ("l1", "accuracy_pct"): 85.8}
    assert results._of_this_run(sp, "table5", inside) is sp
    kept = results._of_this_run(sp, "table5", {**inside, ("l1", "parameters"): 21_554.0})
    assert kept is not None and list(kept.table) == ["table4"]


def test_a_near_net_at_its_budget_nets_ratio_is_one_row_naming_both():
    reports = results.Reports(ROOT / "reports")
    metrics = reports.json("metrics.json")
    lines = results.table5(reports)
    for criterion in CRITERIA:
        near = metrics.get(f"{criterion}_near")
        same = near is not None and near["ratio"] == metrics[criterion]["ratio"]
        both = [line for line in lines if line.startswith(f"| {criterion}, budget = near")]
        apart = [line for line in lines if line.startswith(f"| {criterion}, near")]
        assert (len(both), len(apart)) == ((1, 0) if same else (0, int(near is not None)))


def test_the_deploy_block_shows_each_paths_time_the_fastest_and_its_speedup(tmp_path):
    columns = "size,criterion,parameters,macs,threads,path,ms,gflops,peak_gflops,share_of_peak,"
    columns += "x_unpruned_eager,unpruned_eager_ms,torch_test_acc,int8_test_acc\n"
    rows = [
        f"{size},l2,{n},1000,2,{path},{ms},1,100,{share},{x},{unpruned},{acc},{int8}"
        for size, n, unpruned, acc, int8 in (
            ("paper", 1387000, 150.0, "", ""),
            ("cpu", 21188, "", 0.886, 0.884),
        )
        for path, ms, share, x in (
            ("eager", 8.0, 0.1, 18.75),
            ("channels_last", 6.0, 0.15, 25.0),
            ("compile", 5.0, 0.2, 30.0),
            ("ort fp32", 2.0, 0.45, 75.0),
            ("ort int8", 3.0, 0.3, 50.0),
        )
    ]
    (tmp_path / "deploy.csv").write_text(columns + "\n".join(rows) + "\n")
    lines = results.deploy(results.Reports(tmp_path))
    times = "8.00 | 6.00 | 5.00 | 2.00 | 3.00 | ort fp32: 45 %"
    assert f"| paper, l2 | 1,387,000 | 2 | {times} | 75× | – (untrained) |" in lines
    assert f"| cpu, l2 | 21,188 | 2 | {times} | – | 88.60 / 88.40 |" in lines
    assert "The unpruned full-width net in torch eager: 150–150 ms." in lines[0]
    (summary,) = results.deploy_summary(results.Reports(tmp_path))
    assert "fastest on ort fp32: 2.00 ms, 75× the unpruned net" in summary
    assert "(the paper: 12.1×), at 45 % of the CPU's measured peak" in summary
    assert "score -0.20 points against torch" in summary
