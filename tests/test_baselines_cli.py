"""The plugin interface, artifacts and `nyud baseline` end to end through the dataset store."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from nyud.baselines import artifacts, registry
from nyud.baselines.interface import Baseline, Sample, TrainingSet, parse_config
from nyud.baselines.support.methods import LPConfig
from nyud.baselines.toyscenes import VOCABULARY, random_scene, render
from nyud.camera import CameraParams
from nyud.cli import main
from nyud.errors import InputFormatError, UserError
from nyud.regions import region_map
from tests.baseline_fixtures import ConstantConfig, ConstantStructure

BUILTIN = ("support-image-plane-rules", "support-structure-class-rules", "support-classifier", "support-lp",
           "structure-classifier", "structure-lp")


def toy_samples(n: int, seed: int = 0, size=(160, 120)):
    rng = np.random.default_rng(seed)
    out, intr = [], None
    for k in range(n):
        frame, ann, intr = render(random_scene(rng), width=size[0], height=size[1], names=VOCABULARY,
                                  pitch_deg=float(rng.uniform(8, 25)), camera_x=float(rng.uniform(-0.4, 0.4)),
                                  frame_id=f"toy_{k:04d}/d-{k}.0-{k}", seed=k)
        out.append(Sample(frame, ann))
    return out, CameraParams(rgb=intr, depth=intr)


def test_registry_lists_the_builtin_methods_through_entry_points():
    names = registry.available()
    for name in BUILTIN:
        assert name in names
        cls = registry.get(name)
        assert issubclass(cls, Baseline) and cls.name == name
        assert cls.task in ("support", "structure")
    with pytest.raises(UserError, match="no such baseline"):
        registry.get("no-such-method")


def test_parse_config_converts_and_rejects():
    cfg = parse_config(LPConfig, ["lambda_transition=2.5", "sift_atoms=16", "solver=pdlp"])
    assert cfg.lambda_transition == 2.5 and cfg.sift_atoms == 16 and cfg.solver == "pdlp"
    assert parse_config(LPConfig, None) == LPConfig()
    with pytest.raises(UserError, match="unknown config key"):
        parse_config(LPConfig, ["nope=1"])
    with pytest.raises(UserError, match="wrong type"):
        parse_config(LPConfig, ["sift_atoms=many"])
    with pytest.raises(UserError, match="KEY=VALUE"):
        parse_config(LPConfig, ["sift_atoms"])


def test_artifact_round_trip_records_dataset_and_config(tmp_path):
    samples, camera = toy_samples(1)
    model = ConstantStructure(ConstantConfig(k=3))
    with pytest.raises(UserError, match="not been trained"):
        artifacts.save(model, tmp_path / "m.zip")
    model.train(TrainingSet.from_samples(samples, camera, name="toy", version="1.2.3"))
    artifacts.save(model, tmp_path / "m.zip")
    meta = artifacts.read_meta(tmp_path / "m.zip")
    assert meta["schema"] == artifacts.SCHEMA and meta["method"] == "constant-structure"
    assert meta["dataset"]["name"] == "toy" and meta["dataset"]["version"] == "1.2.3"
    assert meta["config"] == {"k": 3}
    loaded = artifacts.load(tmp_path / "m.zip", expected=ConstantStructure)
    assert loaded.value == 4 and loaded.config.k == 3 and loaded.trained_on.version == "1.2.3"
    with pytest.raises(UserError, match="another method"):
        artifacts.load(tmp_path / "m.zip", expected=registry.get("structure-lp"))
    (tmp_path / "bad.zip").write_bytes(b"not a zip")
    with pytest.raises(InputFormatError, match="not a nyud model artifact"):
        artifacts.read_meta(tmp_path / "bad.zip")
    with pytest.raises(InputFormatError, match="not found"):
        artifacts.read_meta(tmp_path / "missing.zip")


def test_lp_baseline_gets_the_obvious_scene_right_after_training():
    samples, camera = toy_samples(10, seed=1, size=(240, 180))
    model = registry.get("support-lp")(parse_config(LPConfig, ["sift_atoms=16"]))
    model.fit(TrainingSet.from_samples(samples[:8], camera))
    from nyud.baselines.support.labels import region_truth
    from nyud.baselines.toyscenes import default_boxes

    frame, ann, intr = render(default_boxes(), width=240, height=180, names=VOCABULARY, pitch_deg=12)
    truth = region_truth(ann)
    pred = model.predict(frame, camera=CameraParams(rgb=intr, depth=intr), regions=truth.regions)
    got = {i: (s, t) for i, s, t in pred.support}
    assert got == truth.support                  # cup-table-floor, picture on the wall, walls on the floor
    assert [pred.structure[r] for r in sorted(pred.structure)] == truth.structure.tolist()
    assert pred.info["n_regions"] == truth.n_regions
    # `tight` is what the LP solution's integrality says (checked here on the solution itself)
    lp = model.solve(model.features(frame, CameraParams(rgb=intr, depth=intr), truth.regions))
    fractionality = float(np.max(np.minimum(np.abs(lp.x), np.abs(1 - lp.x))))
    assert pred.info["max_fractionality"] == pytest.approx(fractionality, abs=1e-9)
    assert pred.info["tight"] is bool(fractionality <= 1e-6)
    assert pred.info["tight"]  # the obvious scene's relaxation has an integral optimum


@pytest.fixture(scope="module")
def toy_store(tmp_path_factory):
    from nyud.store import DatasetStore

    root = tmp_path_factory.mktemp("store")
    samples, camera = toy_samples(8, seed=2)
    with DatasetStore(root).create("toy", "1.0.0", names=VOCABULARY, camera=camera) as writer:
        for s in samples:
            writer.add_frame(s.frame, s.annotation)
        ids = [s.frame.frame_id for s in samples]
        writer.set_splits({"default": {"train": ids[:5], "test": ids[5:]}})
    return root


@pytest.mark.slow
def test_cli_fit_predict_score_for_every_builtin_method(toy_store, tmp_path, capsys):
    cache = tmp_path / "cache"
    scores = {}
    for name in BUILTIN:
        model = tmp_path / f"{name}.zip"
        sub = tmp_path / f"{name}-sub"
        common = ["--store", str(toy_store), "--cache", str(cache)]
        # the former pipeline (OpenCV SIFT, axis-bin normal pyramid, converged logistic
        # regressions), whose toy scores below are exact; the ECCV'12 code's settings (the
        # defaults) run end to end in the tests below and are tested piece by piece in
        # test_support_reference_features.py
        learner = ["--set", "classifier=logistic", "--set", "sift_descriptor=opencv", "--set", "normal_histogram=axis"]
        assert main(["--quiet", "baseline", "fit", name, "--dataset", "toy@1.0.0", "--set", "sift_atoms=8",
                     *learner, "-o", str(model), *common]) == 0
        assert main(["--quiet", "baseline", "predict", name, "--model", str(model), "--dataset", "toy@1.0.0",
                     "-o", str(sub), "--diagnostics", str(tmp_path / f"{name}-diag.json"), *common]) == 0
        manifest = json.loads((sub / "manifest.json").read_text())
        assert manifest["method"] == name and manifest["dataset"] == "toy@1.0.0" and manifest["split"] == "test"
        task = registry.get(name).task
        body = json.loads((sub / f"{task}.json").read_text())
        assert len(body) == 3
        result_path = tmp_path / f"{name}.json"
        assert main(["--quiet", "score", str(sub), "--store", str(toy_store), "-o", str(result_path)]) == 0
        result = json.loads(result_path.read_text())
        assert result["method"] == name and result["task"] == task
        # off the protocol's defaults: marked in the result (one mechanism: config.protocol)
        assert "sift_atoms=8 (protocol " in result["config"]["protocol"]
        assert result["config"]["protocol"].startswith("reduced/changed: ")
        keys = ("support_type_agnostic", "support_type_aware") if task == "support" else \
            ("structure_accuracy", "structure_mean_class_accuracy")
        for key in keys:
            assert 0.0 <= result["metrics"][key] <= 1.0
        scores[name] = result["metrics"]
    # the toy scenes' support is obvious: the LP gets every relation right, and every method
    # (the rules baselines included) clears a concrete floor the LP never falls below
    assert scores["support-lp"]["support_type_agnostic"] == pytest.approx(1.0)
    assert scores["support-lp"]["support_type_aware"] == pytest.approx(1.0)
    for name in ("support-image-plane-rules", "support-structure-class-rules", "support-classifier"):
        assert scores[name]["support_type_agnostic"] >= 0.8, (name, scores[name])
        assert scores[name]["support_type_aware"] >= 0.75, (name, scores[name])
        assert scores["support-lp"]["support_type_aware"] >= scores[name]["support_type_aware"]
    for name in ("structure-classifier", "structure-lp"):
        assert scores[name]["structure_accuracy"] >= 0.9, (name, scores[name])
        assert scores[name]["structure_mean_class_accuracy"] >= 0.9, (name, scores[name])
    # the LP writes its tightness per frame
    diag = json.loads((tmp_path / "support-lp-diag.json").read_text())
    assert len(diag["frames"]) == 3
    for d in diag["frames"].values():  # `tight` is what the LP solution's integrality says
        assert d["tight"] is (d["max_fractionality"] <= 1e-6), d
    tight = sum(d["tight"] for d in diag["frames"].values())
    assert diag["summary"]["lp_tight_frames"] == tight
    assert diag["summary"]["lp_tight_fraction"] == pytest.approx(tight / 3)
    assert main(["--quiet", "baseline", "info", str(tmp_path / "support-lp.zip")]) == 0
    assert '"toy"' in capsys.readouterr().out


def test_cli_errors_are_user_errors(toy_store, tmp_path, capsys):
    assert main(["--quiet", "baseline", "fit", "nope", "--dataset", "toy@1.0.0", "-o", str(tmp_path / "m.zip"),
                 "--store", str(toy_store)]) == 2
    assert "no such baseline" in capsys.readouterr().err
    assert main(["--quiet", "baseline", "fit", "support-lp", "--dataset", "toy@9.9.9",
                 "-o", str(tmp_path / "m.zip"), "--store", str(toy_store)]) == 2
    assert main(["--quiet", "baseline", "fit", "support-lp", "--dataset", "toy@1.0.0", "--split-set", "other",
                 "-o", str(tmp_path / "m.zip"), "--store", str(toy_store)]) == 2
    assert "no such split" in capsys.readouterr().err
    bad = tmp_path / "bad.zip"
    with zipfile.ZipFile(bad, "w") as z:
        z.writestr("artifact.json", json.dumps({"schema": "other/9"}))
    assert main(["--quiet", "baseline", "predict", "support-lp", "--model", str(bad), "--dataset", "toy@1.0.0",
                 "-o", str(tmp_path / "sub"), "--store", str(toy_store)]) == 2
    assert "schema" in capsys.readouterr().err
    assert not (tmp_path / "sub").exists()


def test_feature_cache_keys_follow_content_and_config(tmp_path):
    from nyud.baselines.support.cache import FeatureCache, feature_key, text_key

    a = np.zeros((4, 4), np.float32)
    b = a.copy()
    b[0, 0] = 1
    assert feature_key([a], {"x": 1}) == feature_key([a.copy()], {"x": 1})
    assert feature_key([a], {"x": 1}) != feature_key([b], {"x": 1})
    assert feature_key([a], {"x": 1}) != feature_key([a], {"x": 2})
    assert feature_key([a], {}) != feature_key([a.astype(np.float64)], {})
    cache = FeatureCache(tmp_path)
    calls = []
    assert cache.memo(text_key("k", 1), lambda: calls.append(1) or "v") == "v"
    assert cache.memo(text_key("k", 1), lambda: calls.append(1) or "w") == "v"
    assert cache.memo(text_key("k", 2), lambda: calls.append(1) or "w") == "w"
    assert len(calls) == 2
    # a corrupt entry is recomputed, not trusted
    path = next(tmp_path.rglob("*.npz"))
    path.write_bytes(b"garbage")
    assert FeatureCache(tmp_path).get(path.stem) is None
    assert FeatureCache(None).memo("x", lambda: 5) == 5


def test_cached_and_uncached_training_give_the_same_predictions(tmp_path):
    from nyud.baselines.support.cache import FeatureCache
    from nyud.baselines.support.labels import region_truth

    samples, camera = toy_samples(5, seed=4)
    train = TrainingSet.from_samples(samples[:4], camera)
    cfg = parse_config(LPConfig, ["sift_atoms=8"])
    plain, cached, warm = (registry.get("support-lp")(cfg) for _ in range(3))
    cached.cache = FeatureCache(tmp_path)
    warm.cache = FeatureCache(tmp_path)
    plain.fit(train)
    cached.fit(train)
    warm.fit(train)                       # everything from the cache
    assert warm.cache.hits > 0
    truth = region_truth(samples[4].annotation)
    preds = [m.predict(samples[4].frame, camera=camera, regions=truth.regions) for m in (plain, cached, warm)]
    assert preds[0].support == preds[1].support == preds[2].support
    assert preds[0].structure == preds[1].structure == preds[2].structure


def test_tables_render_from_results(tmp_path):
    from nyud.baselines.tables import main as tables_main

    def result(method, metrics):
        (tmp_path / f"{method}.json").write_text(json.dumps({
            "method": method, "metrics": metrics, "dataset": {"name": "toy", "version": "1.0.0"},
            "split": "test", "split_set": "default"}))

    result("support-lp", {"support_type_agnostic": 0.759, "support_type_aware": 0.726})
    result("structure-classifier", {"structure_accuracy": 0.5, "structure_mean_class_accuracy": 0.25})
    (tmp_path / "support-lp.diagnostics.json").write_text(json.dumps(
        {"summary": {"frames": 4, "lp_tight_frames": 3, "lp_tight_fraction": 0.75}, "frames": {}}))
    assert tables_main([str(tmp_path), "-o", str(tmp_path / "t.md")]) == 0
    text = (tmp_path / "t.md").read_text()
    assert "| Energy Min (LP) | 75.9 | 72.6 | — | — |" in text
    assert "| Classifier | 50.0 | — | 25.0 | — |" in text
    assert "No results yet for: support-image-plane-rules" in text
    assert "tight (integral optimum) in 3/4" in text and "toy@1.0.0" in text


def test_parallel_feature_extraction_fills_the_cache(tmp_path):
    from nyud.baselines.parallel import precompute_features
    from nyud.baselines.support.cache import FeatureCache

    samples, camera = toy_samples(3, seed=6)
    train = TrainingSet.from_samples(samples, camera)
    model = registry.get("support-classifier")()
    with pytest.raises(UserError, match="feature cache"):
        precompute_features(model, train)
    model.cache = FeatureCache(tmp_path)
    assert precompute_features(model, train, workers=2, scheduler="threads") == 3
    assert len(list(tmp_path.rglob("*.npz"))) == 6          # each frame's features and its scene
    model.fit(train)
    assert model.cache.hits == 3            # every frame came from the cache (the one miss is the D_s memo)


def test_parallel_extraction_on_segments_fills_what_training_and_prediction_read(tmp_path):
    """On a segmentation (here the ground-truth regions cut in two), the parallel pass caches
    the regions training reads (segments with the truth transferred) and those prediction reads
    (the segments themselves): the sequential fit and predict that follow only hit the cache."""
    from nyud.baselines.parallel import precompute_features
    from nyud.baselines.segments import renumber
    from nyud.baselines.support.cache import FeatureCache

    samples, camera = toy_samples(3, seed=6)
    train = TrainingSet.from_samples(samples, camera)
    segments = {}
    for smp in samples:
        regions, _ = region_map(smp.annotation.labels, smp.annotation.instances)
        half = (np.arange(regions.shape[1]) >= regions.shape[1] // 2)[None, :]
        segments[smp.frame.frame_id] = renumber(np.where(regions > 0, 2 * regions + half, 0))
    model = registry.get("support-classifier")()
    model.cache = FeatureCache(tmp_path)
    model.train_segments = segments
    model.region_source = "segmentation"
    assert precompute_features(model, train, scheduler="threads", segments=segments, transfer=True) == 3
    assert len(list(tmp_path.rglob("*.npz"))) == 6          # each frame's features and its scene
    model.fit(train)
    assert model.cache.hits == 3            # every training frame came from the cache
    assert precompute_features(model, train, scheduler="threads", segments=segments) == 3
    hits = model.cache.hits
    for smp in samples:
        model.predict(smp.frame, camera=camera, regions=segments[smp.frame.frame_id])
    assert model.cache.hits == hits + 3


def test_run_tables_on_one_local_cluster_equals_the_sequential_run(toy_store, tmp_path):
    """`run_tables --workers 2` (one local dask cluster for the parallel extraction and the
    frame-parallel prediction) writes the same submission as the sequential run."""
    from nyud.baselines.support.run_tables import main as run_tables

    subs = {}
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        assert run_tables(["--dataset", "toy@1.0.0", "--store", str(toy_store), "--out", str(out), "--workers",
                           str(workers), "--set", "sift_atoms=8", "--methods", "support-image-plane-rules"]) == 0
        sub = out / "submissions" / "support-image-plane-rules"
        subs[workers] = {p.name: p.read_bytes() for p in sorted(sub.iterdir())}
        assert (out / "results" / "support-image-plane-rules.json").exists()
    assert subs[1] == subs[2] and len(subs[1]) > 1


def test_segmentation_columns_through_an_instance_submission(toy_store, tmp_path):
    """Support trained and predicted on a segmentation (an instance submission's PNGs of the
    training and test frames) is scored as the Segmentation column; when the segmentation is the
    ground-truth regions themselves (ids shuffled), the ground truth transfers one to one, in
    training and in scoring, and the score equals the GT column's."""
    import cv2

    from nyud.baselines.segments import read_segments, renumber
    from nyud.store import DatasetStore

    ds = DatasetStore(toy_store).open("toy", "1.0.0")
    test_ids = ds.splits["default"]["test"]
    seg = tmp_path / "seg"
    for k, fid in enumerate(list(test_ids) + list(ds.splits["default"]["train"])):
        ann = ds.read_annotation(fid)
        regions, _ = region_map(ann.labels, ann.instances)
        shuffled = np.where(regions > 0, (regions * 7 + 3 + k) % 65000, 0).astype(np.uint16)
        (seg / fid).parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(seg / f"{fid}.png"), shuffled)
    (seg / "manifest.json").write_text(json.dumps({"method": "gt-as-segmentation", "task": "instance",
                                                   "dataset": "toy@1.0.0", "split": "test"}))
    maps = read_segments(seg, test_ids)
    for fid in test_ids:
        assert set(np.unique(maps[fid])) - {0} == set(range(1, int(maps[fid].max()) + 1))
    assert renumber(np.array([[0, 9], [4, 9]])).tolist() == [[0, 2], [1, 2]]

    common = ["--store", str(toy_store)]
    scores = {}
    for column, extra in (("gt", []), ("seg", ["--segmentation", str(seg)])):
        # the Segmentation column's model trains on the training frames' segments (labels transferred)
        model = tmp_path / f"lp-{column}.zip"
        assert main(["--quiet", "baseline", "fit", "support-lp", "--dataset", "toy@1.0.0", "--set", "sift_atoms=8",
                     "-o", str(model), *extra, *common]) == 0
        assert artifacts.load(model).trained_regions == ("segmentation" if column == "seg" else "ground-truth")
        sub = tmp_path / f"sub-{column}"
        assert main(["--quiet", "baseline", "predict", "support-lp", "--model", str(model), "--dataset",
                     "toy@1.0.0", "-o", str(sub), *extra, *common]) == 0
        manifest = json.loads((sub / "manifest.json").read_text())
        assert manifest.get("regions", "ground-truth") == ("segmentation" if column == "seg" else "ground-truth")
        out = tmp_path / f"{column}.json"
        assert main(["--quiet", "score", str(sub), "--store", str(toy_store), "-o", str(out)]) == 0
        result = json.loads(out.read_text())
        assert result["regions"] == ("segmentation" if column == "seg" else "ground-truth")
        scores[column] = result["metrics"]
    assert scores["seg"]["support_type_agnostic"] == pytest.approx(scores["gt"]["support_type_agnostic"])
    assert scores["seg"]["support_type_aware"] == pytest.approx(scores["gt"]["support_type_aware"])
    with pytest.raises(UserError):
        read_segments(tmp_path / "nowhere", test_ids)


def test_predict_in_parallel_a_baseline_without_a_feature_cache(toy_store, tmp_path, monkeypatch):
    """`--workers`/`--scheduler` on a baseline without per-frame features (no cache) predicts
    frame-parallel instead of refusing for want of a feature cache; same submission as in order."""
    class _Entry:
        def load(self):
            return ConstantStructure

    monkeypatch.setattr(registry, "_targets", lambda: {"constant-structure": _Entry()})
    common = ["--store", str(toy_store)]
    model = tmp_path / "c.zip"
    assert main(["--quiet", "baseline", "fit", "constant-structure", "--dataset", "toy@1.0.0", "-o", str(model),
                 *common]) == 0
    for name, extra in (("seq", []), ("par", ["--workers", "2"])):
        assert main(["--quiet", "baseline", "predict", "constant-structure", "--model", str(model), "--dataset",
                     "toy@1.0.0", "-o", str(tmp_path / name), *extra, *common]) == 0
    assert (tmp_path / "par" / "structure.json").read_text() == (tmp_path / "seq" / "structure.json").read_text()


def test_frames_option_cuts_the_split_to_its_first_frames(toy_store, tmp_path, capsys):
    """``--frames N`` (a reduced protocol, said on stderr) trains on and predicts only the first N
    frames of the split; N < 1 is a user error."""
    from nyud.store import DatasetStore

    ds = DatasetStore(toy_store).open("toy", "1.0.0")
    first = ds.splits["default"]["test"][0]
    common = ["--store", str(toy_store)]
    model = tmp_path / "m.zip"
    assert main(["--quiet", "baseline", "fit", "structure-classifier", "--dataset", "toy@1.0.0", "--frames", "1",
                 "--set", "sift_atoms=8", "-o", str(model), *common]) == 0
    assert "REDUCED: the first 1 of" in capsys.readouterr().err
    sub = tmp_path / "sub"
    assert main(["--quiet", "baseline", "predict", "structure-classifier", "--model", str(model), "--dataset",
                 "toy@1.0.0", "--frames", "1", "-o", str(sub), *common]) == 0
    written = [p for p in sub.rglob("*") if p.is_file() and p.name != "manifest.json"]
    assert written and all(first.split("/")[-1] in str(p) or p.suffix == ".json" for p in written)
    assert main(["--quiet", "baseline", "fit", "structure-classifier", "--dataset", "toy@1.0.0", "--frames", "0",
                 "-o", str(tmp_path / "x.zip"), *common]) == 2


def test_frames_and_set_mark_a_reduced_protocol_and_execution_keys_do_not(toy_store, tmp_path, monkeypatch, capsys):
    """`fit --frames N` and a result-changing `--set` are carried from the model artifact into
    the submission's config.protocol (and so the result's); `--set workers=2` is not a change."""
    from tests.baseline_fixtures import ConstantStructure

    class Entry:
        def load(self):
            return ConstantStructure

    monkeypatch.setattr(registry, "_targets", lambda: {"constant-structure": Entry()})
    common = ["--dataset", "toy@1.0.0", "--store", str(toy_store)]

    def run(*fit_args):
        model, sub = tmp_path / "m.zip", tmp_path / "sub"
        assert main(["--quiet", "baseline", "fit", "constant-structure", *common, *fit_args, "-o", str(model)]) == 0
        assert main(["--quiet", "baseline", "predict", "constant-structure", "--model", str(model), *common,
                     "-o", str(sub)]) == 0
        return json.loads((sub / "manifest.json").read_text())["config"]

    assert run() == {"k": 1}                                       # the protocol: no mark
    config = run("--frames", "2", "--set", "k=3")
    assert config["k"] == 3 and config["protocol"] == ("reduced/changed: k=3 (protocol 1); trained on the first "
                                                       "2 of 5 frames of default/train")
    assert "reduced/changed: k=3" in capsys.readouterr().err
    meta = artifacts.read_meta(tmp_path / "m.zip")
    assert meta["protocol_cuts"] == ["trained on the first 2 of 5 frames of default/train"]
