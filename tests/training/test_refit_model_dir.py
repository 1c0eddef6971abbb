"""The refit model directory's manifest: built from the typed source manifest, changed only where the refit says."""

from __future__ import annotations

import dataclasses
import hashlib

from canonnav.export.config import ModelConfig
from canonnav.models import default_model_dir
from canonnav.runtime.manifest import Manifest, load_manifest
from canonnav.training.refit_model_dir import head_fields, refit_manifest


def test_refit_manifest_changes_only_the_head_and_round_trips():
    src = load_manifest(default_model_dir())
    cfg = dataclasses.replace(ModelConfig.from_dict(src.network), trav_ring=(0.3, 0.6), trav_hidden=8)
    graph = b"not really onnx"
    new = refit_manifest(src, graph, cfg, {"note": "test"})
    assert new.name == src.name + "-trav-refit"
    assert refit_manifest(src, graph, cfg, {}, name="other").name == "other"
    entry = new.graphs["traversability"]
    assert entry.sha256 == hashlib.sha256(graph).hexdigest() and entry.size_bytes == len(graph)
    assert entry.inputs == src.graphs["traversability"].inputs and entry.file == src.graphs["traversability"].file
    assert {g: e for g, e in new.graphs.items() if g != "traversability"} == {
        g: e for g, e in src.graphs.items() if g not in ("traversability", "planner")}
    assert "planner" in src.graphs and new.fused == {}  # the default's planner.onnx holds the old head: left out
    assert new.network == {**src.network, **head_fields(cfg)} and new.network["trav_ring"] == [0.3, 0.6]
    assert new.provenance["traversability_refit"] == {"source": src.name, "note": "test"}
    assert {k: v for k, v in new.provenance.items() if k != "traversability_refit"} == {
        k: v for k, v in src.provenance.items() if k != "traversability_refit"}
    untouched = [f.name for f in dataclasses.fields(Manifest) if f.name not in ("name", "graphs", "network",
                                                                                  "provenance", "fused")]
    assert all(getattr(new, f) == getattr(src, f) for f in untouched)
    assert Manifest.from_dict(new.to_dict()) == new  # what Manifest.write writes reads back the same
