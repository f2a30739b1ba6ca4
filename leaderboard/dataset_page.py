"""The leaderboard site's "Dataset" page of each dataset version: what the frames contain.

For every dataset version the site's results were scored on and the dataset store holds,
:func:`write_dataset_pages` computes :mod:`nyud.datastats` statistics frame by frame (cached in
``DIR/datasets/<name>@<version>/stats.json`` keyed by the version's content hash: versions are
immutable, so a cached page is reused as is) and writes ``DIR/dataset-<name>@<version>.html``
with the figures of ``nyud stats -o`` beside it. Optionally a folder or archive of real label
maps (the 654 NYU V2 test maps) is compared, with the total-variation distance.
"""

from __future__ import annotations

import html
import json
import re
from collections.abc import Callable, Sequence
from pathlib import Path

from nyud.datastats.report import THESIS_OBJECTS_PER_IMAGE


def dataset_slug(ref: str) -> str:
    """File name of a version's page, e.g. ``dataset-synthetic@1.0.0.html``."""
    return "dataset-" + re.sub(r"[^A-Za-z0-9@._-]+", "_", ref) + ".html"


def _e(text) -> str:
    return html.escape(str(text), quote=True)


def _pct(v) -> str:
    return "-" if v is None else f"{100 * v:.1f} %"


def dataset_statistics_cached(datasets_root: str | Path, ref: str, out: Path, *,
                              reference: str | Path | None = None, classes: str = "nyu13") -> dict | None:
    """``stats.json`` of ``ref`` (``NAME@VERSION``) in ``out``, computed unless cached for its content
    hash; ``None`` when the store does not hold that version."""
    from nyud.datastats import sources
    from nyud.datastats.report import comparison, write_report
    from nyud.errors import NyudError
    from nyud.store import DatasetStore

    name, _, version = ref.partition("@")
    store = DatasetStore(datasets_root)
    try:
        with store.open(name, version) as ds:
            content_hash = ds.content_hash
    except NyudError:
        return None
    cached = out / "stats.json"
    if cached.is_file():
        data = json.loads(cached.read_text())
        if data.get("content_hash") == content_hash and data.get("compare_with") == (str(reference) if reference else None):
            return data
    stats = sources.dataset_statistics(datasets_root, name, version, classes=classes)
    compare = None
    if reference is not None:
        compare = comparison(stats, sources.label_map_statistics(reference, classes=classes))
    meta = {"dataset": ref, "content_hash": content_hash, "source": "store", "split": None, "classes": classes,
            "compare_with": str(reference) if reference else None}
    write_report(out, stats.compute(), compare, meta=meta)
    return json.loads(cached.read_text())


def dataset_page_html(data: dict, figures: Sequence[str]) -> str:
    """The body of one version's page from its ``stats.json`` and figure paths (relative)."""
    s, cmp = data["statistics"], data.get("compare")
    obj = s["objects_per_image"] or {}
    sup = s["support"] or {}
    rows = [("frames (labelled)", f"{s['frames']} ({s['labelled_frames']})"),
            ("scenes", s["scenes"]),
            ("scene types", ", ".join(f"{t} {v['scenes']}" for t, v in s["scene_types"].items())),
            ("labelled objects per image", f"mean {obj['mean']:.1f}, median {obj['median']:.1f}" if obj else "-"),
            ("unlabelled pixels", _pct(s["unlabelled_share"])),
            ("missing depth", _pct((s["depth"] or {}).get("missing_share"))),
            ("support relations", f"{sup.get('relations', 0)} (below {sup.get('from_below', 0)}, behind "
                                  f"{sup.get('from_behind', 0)}, hidden supporter {sup.get('hidden_supporter', 0)})"
                                  if sup else "-"),
            ("frames with a support chain >= 3 deep", f"{sup['frames_with_chain_3']} / {sup['frames']}" if sup else "-")]
    parts = [f"<p>Statistics of every frame of <code>{_e(data['dataset'])}</code> (content hash "
             f"<code>{_e(data['content_hash'][:16])}</code>), computed with <code>nyud stats</code> "
             "(docs/dataset-statistics.md).</p>",
             "<table><tbody>" + "".join(f"<tr><th>{_e(k)}</th><td>{_e(v)}</td></tr>" for k, v in rows) + "</tbody></table>",
             f'<p class="muted">NYU Depth V2: {THESIS_OBJECTS_PER_IMAGE:.1f} labelled objects per image '
             "(35,064 objects in 1,449 images), reported in the thesis (ch. 3).</p>"]
    head = "<tr><th>class</th><th>share of labelled pixels</th><th>frames</th>"
    head += "<th>reference</th></tr>" if cmp else "</tr>"
    body = []
    for k, name in enumerate(s["class_names"]):
        row = f"<tr><td>{_e(name)}</td><td>{_pct(s['class_share'][k])}</td><td>{s['class_frames'][k]}</td>"
        row += f"<td>{_pct(cmp['reference_class_share'][k])}</td></tr>" if cmp else "</tr>"
        body.append(row)
    parts.append(f'<h2>Pixels per class ({_e(data["classes"])})</h2><table class="sortable"><thead>{head}</thead>'
                 f"<tbody>{''.join(body)}</tbody></table>")
    if cmp:
        parts.append(f"<p>Total-variation distance to {_e(cmp['reference_frames'])} reference label maps "
                     f"(<code>{_e(data.get('compare_with'))}</code>): <b>{cmp['total_variation']:.3f}</b>; "
                     f"reference unlabelled share {_pct(cmp['reference_unlabelled_share'])}.</p>")
    parts += [f'<figure><img src="{_e(f)}" alt="{_e(Path(f).stem)}"></figure>' for f in figures]
    return "\n".join(parts)


def statistics_folder(root: str | Path, ref: str) -> Path:
    """Where the site keeps a version's ``stats.json`` and figures."""
    return Path(root) / "datasets" / ref.replace("/", "_")


def write_dataset_pages(root: str | Path, refs: Sequence[str], datasets_root: str | Path | None,
                        page: Callable[[str, str], str], *, reference: str | Path | None = None) -> dict[str, list[Path]]:
    """Write the Dataset page of every version in ``refs`` the store holds.

    Returns ``{ref: [written files]}`` (the page first); versions the store lacks are left out.
    ``page(title, body)`` wraps a body in the site's page template.
    """
    from nyud.io import atomic_write_text

    root = Path(root)
    out: dict[str, list[Path]] = {}
    if datasets_root is None:
        return out
    for ref in dict.fromkeys(refs):
        folder = statistics_folder(root, ref)
        data = dataset_statistics_cached(datasets_root, ref, folder, reference=reference)
        if data is None:
            continue
        figures = sorted(folder.glob("*.png"))
        path = root / dataset_slug(ref)
        atomic_write_text(path, page(f"Dataset {ref}", dataset_page_html(
            data, [f.relative_to(root).as_posix() for f in figures])))
        out[ref] = [path, folder / "stats.json", *figures]
    return out
