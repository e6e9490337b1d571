"""The MLflow UI as a user opens it: an MLflow server over the store the smoke pipeline and a
sweep wrote, driven in headless Chromium (Debian's, /usr/bin/chromium, through playwright).
The tests read what the runs table shows against the store, and write their screenshots of
the runs table and the compare view under pytest's temporary directory (docs/experiments.md
shows copies of them from reports/ui/: copy a new pair there by hand to refresh them)."""

from __future__ import annotations

import json
import re
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import missing_tool, mlflow_runs, mlflow_server

from aerofdc.tracking import UI_QUERY

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
try:
    from playwright import sync_api as playwright
except ImportError:  # uv sync installs it
    playwright = None  # type: ignore[assignment]


@pytest.fixture(scope="session", autouse=True)
def browser_tools() -> None:
    """Skip (with CI=true fail: conftest.missing_tool) without playwright or Chromium, before
    the `swept` fixture runs the pipeline for nothing."""
    if playwright is None:
        missing_tool("playwright is not installed (uv sync installs it)")
    if not Path(CHROMIUM).is_file():
        missing_tool("no Chromium (apt-get install chromium; .ci/run does)")


@pytest.fixture(scope="module")
def shots(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("ui")


@pytest.fixture(scope="module")
def server(swept) -> Iterator[tuple[str, Path]]:
    """The URL of `mlflow server` over the swept run's store, and that run's folder."""
    work, _ = swept
    with mlflow_server(f"sqlite:///{work / 'mlflow.db'}", work / "server.log") as url:
        yield url, work


@pytest.fixture(scope="module")
def page(server) -> Iterator:
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
        page = browser.new_page(viewport={"width": 1600, "height": 1000})
        page.set_default_timeout(120_000)
        yield page
        browser.close()


def experiment_id(work: Path) -> str:
    return str(mlflow_runs(work)[0].info.experiment_id)


def show_columns(page, names: list[str]) -> None:
    """Tick (or untick) columns in the runs table's Columns menu, as a user does."""
    page.get_by_role("button", name="Columns", exact=True).click()
    tree = page.get_by_test_id("column-selector-tree")
    for name in names:
        page.get_by_placeholder("Search columns").fill(name)
        # a title that is `name` itself, not one that contains it (`l2.size_mb` for size_mb)
        whole = re.compile(f"^{re.escape(name)}$")
        tree.locator("[class*=tree-title]").filter(has_text=whole).first.click()
    page.keyboard.press("Escape")


def cell(page, run_id: str, metric: str) -> str:
    """The text of run `run_id`'s `metric` cell in the runs table (ag-grid: the cells of a
    row's unpinned part sit in a row element with the run's id, one per column)."""
    return page.locator(f'[role=row][row-id="{run_id}"] [col-id="metrics.`{metric}`"]').inner_text()


def test_the_runs_table_shows_the_pipeline_with_accuracy_size_and_latency(server, page, shots):
    url, work = server
    page.goto(f"{url}/#/experiments/{experiment_id(work)}/runs{UI_QUERY}")
    page.get_by_text("Run Name").first.wait_for()
    assert "/runs" in page.url  # the experiment opens on its training runs, not GenAI's overview
    if page.get_by_role("button", name="Close").count():  # the MLflow Assistant's panel
        page.get_by_role("button", name="Close").first.click()
    # accuracy, size and latency of every evaluated net; the table's default columns
    # Dataset, Source and Models say nothing here, and the click unticks them
    show_columns(page, ["accuracy", "size_mb", "latency_ms", "Dataset", "Source", "Models"])
    headers = set(page.get_by_role("columnheader").all_inner_texts())
    assert {"Run Name", "accuracy", "size_mb", "latency_ms"} <= headers
    assert "Dataset" not in headers
    top = [r for r in mlflow_runs(work) if "mlflow.parentRunId" not in r.data.tags]
    stages = {r.data.tags["stage"] for r in top}
    assert {"finetune", "compare", "prune", "evaluate"} <= stages
    for r in top:  # every stage's run, by the name that says what it ran
        assert page.get_by_role("link", name=r.info.run_name, exact=True).count(), r.info.run_name
    # a sweep's row expands to its members
    sweep = page.get_by_role("row").filter(has_text="sweep finetune")
    assert sweep.count() == 1
    members = page.get_by_role("link").filter(has_text=re.compile("^finetune profile=smoke"))
    assert members.count() == 0  # nested: hidden until their parent expands
    sweep.get_by_role("button").first.click()
    members.first.wait_for()
    assert members.count() == 3
    # the evaluate runs, one per net, expanded for the screenshot
    (evaluate,) = [r.info.run_name for r in top if r.data.tags["stage"] == "evaluate"]
    row = page.get_by_role("row").filter(has=page.get_by_role("link", name=evaluate, exact=True))
    row.get_by_role("button").first.click()
    page.get_by_role("link", name="evaluate l2", exact=True).wait_for()
    # each net's accuracy as the table shows it: the number its evaluate run logged, which is
    # the one evaluate wrote to reports/metrics.json
    metrics = json.loads((work / "reports" / "metrics.json").read_text())
    nets = [r for r in mlflow_runs(work) if "net" in r.data.tags]
    assert {r.data.tags["net"] for r in nets} == {"unpruned", "random", "l1", "l2", "taylor"}
    for r in nets:
        logged = r.data.metrics["accuracy"]
        assert logged == pytest.approx(metrics[r.data.tags["net"]]["accuracy"], rel=1e-9)
        shown = cell(page, r.info.run_id, "accuracy")
        assert float(shown) == pytest.approx(logged, rel=1e-9), (r.info.run_name, shown, logged)
    page.screenshot(path=str(shots / "runs_table.png"))
    assert (shots / "runs_table.png").stat().st_size > 10_000


def test_the_compare_view_lines_the_sweep_members_up_by_their_swept_value(server, page, shots):
    url, work = server
    members = [
        r for r in mlflow_runs(work, "tags.sweep_member = 'true'") if r.info.status == "FINISHED"
    ]
    assert len(members) == 2
    ids = ",".join(f'"{r.info.run_id}"' for r in members)
    query = f'runs=[{ids}]&experiments=["{experiment_id(work)}"]&{UI_QUERY[1:]}'
    page.goto(f"{url}/#/compare-runs?{query}")
    page.get_by_text("cv.fold").first.wait_for()
    page.locator(".js-plotly-plot").first.wait_for()  # the parallel-coordinates plot
    page.wait_for_timeout(2000)
    text = page.inner_text("body")
    for r in members:
        assert r.info.run_name in text
    assert "mean_table4_test_acc" in text
    page.screenshot(path=str(shots / "compare_sweep.png"), full_page=True)
    assert (shots / "compare_sweep.png").stat().st_size > 10_000
