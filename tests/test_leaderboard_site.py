"""Static site: ranking, escaping, and a real headless Chromium check of the pages."""

from __future__ import annotations

from pathlib import Path

import pytest
from test_leaderboard_fixtures import FakeDatasetStore, make_result

from nyud.cli import main
from nyud.leaderboard.site import leaderboard_entries, write_site
from nyud.leaderboard.store import ResultsStore

CHROMIUM = Path("/usr/bin/chromium")
CHROMEDRIVER = Path("/usr/bin/chromedriver")


def support(method, agnostic, aware, **kw):
    return make_result(method, metrics={"support_type_agnostic": agnostic, "support_type_aware": aware}, **kw)


@pytest.fixture
def store(tmp_path):
    with ResultsStore(tmp_path / "lb.sqlite", datasets=FakeDatasetStore()) as db:
        yield db


def fill(db):
    """Fabricated fixture results over several tasks (test data only)."""
    db.add(support("support-image-plane-rules", 0.64, 0.51))
    db.add(support("support-structure-class-rules", 0.72, 0.58))
    db.add(support("support-classifier", 0.70, 0.63))
    db.add(support("support-lp", 0.76, 0.73))
    db.add(support("support-lp", 0.55, 0.54, config={"regions": "segmentation"}))
    db.add(make_result("structure-lp", "structure",
                       metrics={"structure_accuracy": 0.8, "structure_mean_class_accuracy": 0.79}))
    db.add(make_result("extent-ccrf", "extent", metrics={"boundary_band_error": {"1": 0.2, "5": 0.1}}))
    db.add(make_result("extent-graphcut-4", "extent", metrics={"boundary_band_error": {"1": 0.3, "5": 0.2}}))
    for i, offset in enumerate((0.0, 0.02)):
        db.add(make_result("semantic-rgb-sift-srgb-crf", "semantic", split_set=f"split-{i}", per_image={},
                           metrics={"class_accuracy": 0.43 + offset, "per_class_accuracy": [0.5, 0.4, 0.3],
                                    "confusion": [[5, 1, 0], [1, 4, 1], [0, 2, 3]]},
                           class_names=["wall", "floor", "bed"]))
        db.add(make_result("semantic-rgbd-sift-3d-prior-crf", "semantic", split_set=f"split-{i}", per_image={},
                           metrics={"class_accuracy": 0.53 + offset, "per_class_accuracy": [0.6, 0.5, 0.5]},
                           class_names=["wall", "floor", "bed"]))


def test_ranking_ties_means_and_lower_is_better(store):
    store.add(support("a", 0.5, 0.6))
    store.add(support("b", 0.7, 0.6))
    store.add(support("c", 0.1, 0.2, split_set="s0"))
    store.add(support("c", 0.1, 0.9, split_set="s1"))  # mean 0.55
    entries = leaderboard_entries(store.results(), "support")
    assert [(e.method, e.rank) for e in entries] == [("a", 1), ("b", 1), ("c", 3)]
    assert entries[2].metrics["support_type_aware"] == pytest.approx(0.55)
    assert entries[2].metrics["splits"] == 2
    store.add(make_result("x", "extent", metrics={"boundary_band_error": {"1": 0.4, "3": 0.2}}))
    store.add(make_result("y", "extent", metrics={"boundary_band_error": {"1": 0.1, "3": 0.1}}))
    extent = leaderboard_entries(store.results(), "extent")
    assert [e.method for e in extent] == ["y", "x"]
    assert extent[1].metrics["mean_boundary_band_error"] == pytest.approx(0.3)
    assert extent[1].metrics["boundary_band_error[3]"] == pytest.approx(0.2)


def test_site_pages_escape_and_link(store, tmp_path):
    fill(store)
    store.add(support("<script>alert(1)</script>", 0.1, 0.1))
    index = write_site(store, tmp_path / "site")
    assert index == tmp_path / "site" / "index.html"
    page = (tmp_path / "site" / "task-support.html").read_text()
    assert "<script>alert(1)" not in page and "&lt;script&gt;alert(1)&lt;/script&gt;" in page
    assert 'href="method-support-lp.html#result-' in page and "segmentation regions" in page
    assert "regions=" not in page  # the config is on the method page, not in the ranking
    assert ">type aware (%)</th>" in page and 'title="support_type_aware"' in page
    method = (tmp_path / "site" / "method-support-lp.html").read_text()
    assert "fixture@1.0.0" in method and "dataset content hash" in method and "scored at" in method
    for name in ("tables.html", "plots.html", "task-semantic.html", "task-extent.html", "static/sort.js"):
        assert (tmp_path / "site" / name).is_file()
    html_text = "".join(p.read_text() for p in (tmp_path / "site").glob("*.html"))
    assert "http://" not in html_text and "https://" not in html_text  # nothing from the network
    tables = (tmp_path / "site" / "tables.html").read_text()
    assert "Energy Min (LP)" in tables and "No results yet for: semantic-rgb-sift-srgb-unary" in tables
    # tables with results first, then one folded "not run yet" list naming the methods
    assert tables.index("Table 7.3") < tables.index("Not run yet") < tables.index("Table 5.4")
    assert "<code>instance-jia</code>" in tables
    assert tables.count("reported in the thesis") >= 1 and "measured on NYU Depth V2" in tables
    extent = (tmp_path / "site" / "task-extent.html").read_text()
    assert ">band 1 px (%)</th>" in extent and "boundary_band_error[1]</th>" not in extent


def test_index_shows_the_best_method_per_task_and_dataset(store, tmp_path):
    fill(store)
    index = write_site(store, tmp_path / "site").read_text()
    index = index[index.index('id="best"'):]
    row = index[index.index('<a href="task-support.html">support</a>'):]
    row = row[: row.index("</tr>")]
    assert "ground truth" in row and "support-lp" in row and ">73.0<" in row  # type aware, %
    extent = index[index.index('<a href="task-extent.html">extent</a>'):]
    assert "extent-ccrf" in extent[: extent.index("</tr>")] and "lower is better" in extent


def test_published_pages_carry_no_local_paths(store, tmp_path):
    store.add(support("support-lp", 0.7, 0.6, config={"cache": "/home/someone/cache", "k": 3},
                      submission={"path": "/home/someone/work/submissions/support-lp", "kind": "folder"}))
    write_site(store, tmp_path / "site")
    for page in (tmp_path / "site").glob("*.html"):
        text = page.read_text()
        assert "/home/someone" not in text, page.name
    method = (tmp_path / "site" / "method-support-lp.html").read_text()
    assert "…/support-lp" in method and "…/cache" in method


def test_scrub_paths():
    from nyud.leaderboard.site import scrub_paths

    assert scrub_paths({"a": ["/x/y/z.zip", "rel/path"], "b": "C:\\data\\m.zip", "c": 2}) == \
        {"a": ["…/z.zip", "rel/path"], "b": "…/m.zip", "c": 2}


def test_html_cli_prints_index(store, tmp_path, capsys):
    fill(store)
    store.close()
    assert main(["--quiet", "leaderboard", "html", "--db", str(tmp_path / "lb.sqlite"), "-o", str(tmp_path / "s")]) == 0
    assert capsys.readouterr().out.strip() == str(tmp_path / "s" / "index.html")


# -- real browser ------------------------------------------------------------------------------
@pytest.fixture
def browser(tmp_path):
    if not CHROMIUM.exists() or not CHROMEDRIVER.exists():
        pytest.skip(f"needs Debian chromium + chromium-driver ({CHROMIUM}, {CHROMEDRIVER}); "
                    "install them with apt-get (make test's set-up does, as root)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = str(CHROMIUM)
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                "--disable-component-update", "--disable-sync", "--no-first-run", "--disable-quic",
                "--window-size=1280,1000", f"--user-data-dir={tmp_path / 'chromium-profile'}"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(executable_path=str(CHROMEDRIVER)), options=options)
    try:
        yield driver
    finally:
        driver.quit()


def _console_errors(driver):
    return [entry for entry in driver.get_log("browser") if entry["level"] in ("SEVERE", "ERROR")]


def _images_loaded(driver, timeout: float = 10.0):
    """``[(src, loaded)]`` once every image has finished (lazy images load asynchronously; a
    missing file finishes too, with no pixels, and stays ``False``)."""
    import time

    script = "return Array.from(document.images).map(i => [i.getAttribute('src'), i.complete, i.naturalWidth > 0]);"
    end = time.monotonic() + timeout
    while True:
        state = driver.execute_script(script)
        if all(done for _src, done, _ok in state) or time.monotonic() > end:
            return [[src, done and ok] for src, done, ok in state]
        time.sleep(0.1)


def _overflow(driver):
    return driver.execute_script(
        "return [document.documentElement.scrollWidth, document.documentElement.clientWidth];")


SCREENSHOTS = Path(__file__).resolve().parents[1] / "test-output" / "screenshots"


@pytest.mark.slow
@pytest.mark.browser
def test_pages_in_headless_chromium(store, tmp_path, browser):
    """Every page: no console errors, every image loaded, no horizontal overflow at 1,280 px,
    thesis rows in each table that has them; a screenshot of each page is saved for review
    (test-output/screenshots/, NYUD_SCREENSHOTS to choose the folder)."""
    import json
    import os

    from selenium.webdriver.common.by import By

    fill(store)
    # the registry's other tasks, a second class set, and the shape benchmark (Fig. 8.4)
    store.add(make_result("semantic-rgbd-sift-3d-prior-crf", "semantic", per_image={}, class_set="nyuv1",
                          metrics={"class_accuracy": 0.6}))
    for method, acc in (("completion-visible", 0.55), ("completion-ccrf", 0.61)):
        store.add(make_result(method, "completion", per_image={}, occupancy="binary", metrics={
            "completion_accuracy": acc, "completion_fpr": 0.1, "completion_tpr": 0.3}))
    store.add(make_result("proposals-gupta", "tree", per_image={}, cub_complete=True, metrics={
        "weighted_cub": 0.6, "unweighted_cub": 0.5, "num_regions": 120.0, "cub_by_stage": [0.8, 0.7]}))
    store.add(make_result("region-features-rgbd", "region-classes", per_image={}, class_set="inst20",
                          metrics={"region_accuracy": 0.5, "region_class_accuracy": 0.4}))
    (tmp_path / "figure-8.4.json").write_text(json.dumps({
        "schema": "nyud.figure-8.4/1", "protocol": "reduced demo protocol", "images": 16,
        "methods": [{"method": "ccrf", "label": "CCRF", "params": {"cap": 6.0},
                     "boundary_band_error": {"1": 0.2, "3": 0.15, "10": 0.1}}]}))
    index = write_site(store, tmp_path / "site", figure_8_4=tmp_path / "figure-8.4.json")
    site = index.parent
    shots = Path(os.environ.get("NYUD_SCREENSHOTS", SCREENSHOTS))
    shots.mkdir(parents=True, exist_ok=True)
    pages = sorted(p.name for p in site.glob("*.html"))
    assert {"index.html", "tables.html", "plots.html", "method-support-lp.html", "task-completion.html",
            "task-tree.html", "task-region-classes.html"} <= set(pages)
    assert "shapes-benchmark.png" in (site / "plots.html").read_text()
    browser.set_window_size(1280, 1000)
    for page in pages:
        browser.get((site / page).as_uri())
        assert browser.execute_script("return document.readyState") == "complete"
        assert _console_errors(browser) == [], page
        images = _images_loaded(browser)
        assert all(ok for _src, ok in images), (page, images)
        width, client = _overflow(browser)
        assert width <= client, f"{page} overflows horizontally at 1,280 px: {width} > {client}"
        height = browser.execute_script("return document.documentElement.scrollHeight")
        browser.set_window_size(1280, min(max(height + 120, 600), 6000))
        assert browser.save_screenshot(str(shots / (page[:-5] + ".png")))
        browser.set_window_size(1280, 1000)
    browser.get((site / "plots.html").as_uri())
    assert len(_images_loaded(browser)) >= 5  # plots really are on the page

    # every table with thesis numbers shows them, in their own marked body
    browser.get((site / "tables.html").as_uri())
    from nyud.leaderboard.thesis import thesis_tables

    filled = browser.find_elements(By.CSS_SELECTOR, "table.sortable.results")
    assert {t.get_attribute("data-table") for t in filled} >= {"4.1", "7.3", "7.4"}
    for details in browser.find_elements(By.CSS_SELECTOR, "ul.not-run details"):
        details.find_element(By.TAG_NAME, "summary").click()  # open the folded thesis tables
    for table in browser.find_elements(By.CSS_SELECTOR, "table.results"):
        table_id = table.get_attribute("data-table")
        rows = table.find_elements(By.CSS_SELECTOR, "tbody.thesis tr.thesis")
        assert len(rows) == len(thesis_tables()[table_id].rows), table_id
        assert "reported in the thesis" in table.text.lower(), table_id

    browser.get((site / "task-support.html").as_uri())
    table = browser.find_element(By.CSS_SELECTOR, "table.sortable")

    def column(name):
        headers = [h.text.replace("▲", "").replace("▼", "").strip() for h in table.find_elements(By.CSS_SELECTOR, "thead th")]
        index = headers.index(name)
        return [row.find_elements(By.TAG_NAME, "td")[index].text for row in table.find_elements(By.CSS_SELECTOR, "tbody tr")]

    # hand-made results are marked "(reported)"
    assert column("method")[0] == "support-lp (reported)"  # ranked by type-aware accuracy
    header = next(h for h in table.find_elements(By.CSS_SELECTOR, "thead th") if h.text.startswith("type agnostic"))
    header.click()
    assert header.get_attribute("aria-sort") == "ascending"
    values = [float(v) for v in column("type agnostic (%)")]
    assert values == sorted(values) and values[0] == 64.0
    header.click()
    assert header.get_attribute("aria-sort") == "descending"
    assert [float(v) for v in column("type agnostic (%)")] == sorted(values, reverse=True)
    method_header = next(h for h in table.find_elements(By.CSS_SELECTOR, "thead th") if h.text.startswith("method"))
    method_header.click()
    assert column("method") == sorted(column("method"))
    assert _console_errors(browser) == []
    print(f"screenshots: {shots}")


# -- demo stage --------------------------------------------------------------------------------
REPO = Path(__file__).resolve().parents[1]
STAGE = REPO / "demo" / "stages" / "90_leaderboard.sh"


def _run_stage(demo: Path):
    import os
    import subprocess
    import sys

    nyud = Path(sys.executable).with_name("nyud")
    env = {**os.environ, "DEMO": str(demo), "NYUD": str(nyud), "PY": sys.executable,
           "DATASETS": str(demo / "datasets"), "NYUD_HOME": str(demo / "datasets")}
    return subprocess.run(["bash", "-euo", "pipefail", str(STAGE)], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_demo_stage_on_fixture_results(tmp_path):
    demo = tmp_path / "demo"
    with ResultsStore(demo / "leaderboard.sqlite", datasets=FakeDatasetStore()) as db:
        fill(db)  # test fixtures only: the real demo uses what stage 50 scored
    done = _run_stage(demo)
    assert done.returncode == 0, done.stderr
    index = demo / "leaderboard" / "index.html"
    assert f"leaderboard index page: {index}" in done.stdout
    outputs = (demo / "OUTPUTS.txt").read_text()
    assert f"leaderboard page:        {index}" in outputs
    assert (demo / "leaderboard" / "tables" / "fixture@1.0.0" / "table-7.3.tex").is_file()
    assert (demo / "leaderboard" / "plots" / "fixture@1.0.0" / "support-summary.svg").is_file()
    assert "plots not drawn (no data yet):" in done.stdout and "tables: fixture@1.0.0: no results yet" in done.stdout


def test_demo_stage_without_results_says_so(tmp_path):
    demo = tmp_path / "demo"
    demo.mkdir()
    done = _run_stage(demo)
    assert done.returncode == 0, done.stderr
    assert "no results were recorded" in done.stdout
    assert "skipped, no results recorded" in (demo / "OUTPUTS.txt").read_text()
    assert not (demo / "leaderboard.sqlite").exists()


def test_regenerating_drops_pages_of_removed_results_only(store, tmp_path):
    fill(store)
    site = tmp_path / "site"
    write_site(store, site)
    mine = site / "notes-by-a-human.txt"
    mine.write_text("keep me")
    assert (site / "method-extent-ccrf.html").is_file()
    for result in store.results(task="extent"):
        store.remove(result.id)
    write_site(store, site)
    assert not (site / "method-extent-ccrf.html").exists() and not (site / "task-extent.html").exists()
    assert not list((site / "plots").rglob("boundary-band-error.*"))
    assert mine.read_text() == "keep me" and (site / "method-support-lp.html").is_file()


def test_gt_and_segmentation_results_of_one_method_are_separate_rows(store):
    store.add(support("support-lp", 0.76, 0.73, regions="ground-truth"))
    store.add(support("support-lp", 0.55, 0.54, regions="segmentation", scored_at="2026-01-03T00:00:00Z"))
    store.add(support("support-lp", 0.70, 0.70, config={"regions": "ground_truth"},
                      scored_at="2026-01-04T00:00:00Z"))  # the same GT entry: replaces the first
    entries = leaderboard_entries(store.results(), "support")
    assert [(e.config.get("regions"), e.metrics["support_type_aware"]) for e in entries] == \
        [("ground_truth", pytest.approx(0.70)), ("segmentation", pytest.approx(0.54))]
