"""The MLflow UI as a user opens it: an MLflow server over the store the smoke pipeline and a
sweep wrote, driven in headless Chromium (Debian's, /usr/bin/chromium, through playwright).
Screenshots of the runs table and the compare view go to reports/ui/ (the README shows them)."""

from __future__ import annotations

import re
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from conftest import ROOT, mlflow_runs, mlflow_server

from aerofdc.tracking import UI_QUERY

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
SHOTS = ROOT / "reports" / "ui"
playwright = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")
pytestmark = pytest.mark.skipif(
    not Path(CHROMIUM).is_file(), reason="no Chromium (apt-get install chromium; .ci/run does)"
)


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


def test_the_runs_table_shows_the_pipeline_with_accuracy_size_and_latency(server, page):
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
    SHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SHOTS / "runs_table.png"))


def test_the_compare_view_lines_the_sweep_members_up_by_their_swept_value(server, page):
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
    page.screenshot(path=str(SHOTS / "compare_sweep.png"), full_page=True)
