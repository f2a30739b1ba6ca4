"""The leaderboard site's Dataset page per dataset version (leaderboard/dataset_page.py)."""

from __future__ import annotations

import cv2
import numpy as np
from store_fixtures import fill_version

from nyud.leaderboard.dataset_page import dataset_slug, write_dataset_pages
from nyud.store import DatasetStore


def test_dataset_page_statistics_figures_and_cache(tmp_path):
    store = DatasetStore(tmp_path / "store")
    with store.create("toy", "1.0.0", names=("wall", "floor", "table", "cup")) as w:
        fill_version(w, n=4)
    maps = tmp_path / "maps"
    maps.mkdir()
    cv2.imwrite(str(maps / "a.png"), np.full((4, 4), 12, np.uint8))  # all wall
    site = tmp_path / "site"
    pages = write_dataset_pages(site, ["toy@1.0.0", "missing@2.0.0"], tmp_path / "store",
                                lambda title, body: f"<h1>{title}</h1>{body}", reference=maps)
    assert list(pages) == ["toy@1.0.0"]  # a version the store lacks gets no page
    page = pages["toy@1.0.0"][0]
    assert page.name == dataset_slug("toy@1.0.0") == "dataset-toy@1.0.0.html"
    text = page.read_text()
    assert "<h1>Dataset toy@1.0.0</h1>" in text and "Total-variation distance" in text
    assert "labelled objects per image</th><td>mean 4.0" in text
    for fig in ("class-share.png", "depth-histogram.png", "support-chains.png"):
        assert f"datasets/toy@1.0.0/{fig}" in text and (site / "datasets" / "toy@1.0.0" / fig).is_file()
    # versions are immutable: a second run reuses the cached statistics
    stats = site / "datasets" / "toy@1.0.0" / "stats.json"
    before = stats.stat().st_mtime_ns
    write_dataset_pages(site, ["toy@1.0.0"], tmp_path / "store", lambda t, b: b, reference=maps)
    assert stats.stat().st_mtime_ns == before
    assert write_dataset_pages(site, ["toy@1.0.0"], None, lambda t, b: b) == {}
