"""A sweep manifest lets a cached experiment be skipped — and only while nothing it depends on changed."""
import json

from runners import manifest, records


def test_manifest_skips_only_when_everything_is_unchanged(tmp_path):
    sweep, recs, mans = tmp_path / "sweep", tmp_path / "records", tmp_path / "manifests"
    recs.mkdir()
    for i, key in enumerate(["k1", "k2"]):
        (sweep / str(i)).mkdir(parents=True)
        (sweep / str(i) / "record.json").write_text(json.dumps({"key": key}))
        (recs / f"{key}.json").write_text(json.dumps({"key": key, "status": "converged"}))
    manifest.write("exp", sweep, ["a=1"], manifests=mans)
    assert manifest.check("exp", ["a=1"], manifests=mans, records_dir=recs)
    assert not manifest.check("exp", ["a=2"], manifests=mans, records_dir=recs)  # other sweep arguments
    assert not manifest.check("other", ["a=1"], manifests=mans, records_dir=recs)  # no manifest
    (recs / "k2.json").write_text(json.dumps({"key": "k2", "status": "error"}))
    assert not manifest.check("exp", ["a=1"], manifests=mans, records_dir=recs)  # an error is recomputed
    (recs / "k2.json").unlink()
    assert not manifest.check("exp", ["a=1"], manifests=mans, records_dir=recs)  # a record went missing
    (recs / "k2.json").write_text(json.dumps({"key": "k2", "status": "converged"}))
    m = json.loads((mans / "exp.json").read_text())
    assert m["keys"] == ["k1", "k2"] and m["code_version"] == records.code_version()
    m["stack"] = {**m["stack"], "casadi": "0.0.1"}
    (mans / "exp.json").write_text(json.dumps(m))
    assert not manifest.check("exp", ["a=1"], manifests=mans, records_dir=recs)  # another numeric stack
    m["stack"] = records.stack_versions()
    (mans / "exp.json").write_text(json.dumps(m))
    assert manifest.check("exp", ["a=1"], manifests=mans, records_dir=recs)
    m["code_version"] = "src-other"
    (mans / "exp.json").write_text(json.dumps(m))
    assert not manifest.check("exp", ["a=1"], manifests=mans, records_dir=recs)  # the code changed
