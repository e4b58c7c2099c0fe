"""Pipelines back to files: the TOML `stylize -p` accepts, and its hash.

    >>> text = pipeline_toml(pipeline, "tuned on spot")     # every parameter written out
    >>> pipeline_hash(pipeline)                              # 'sha256:…', the same for equal graphs

tune's best.toml and the batch record's pipeline hash (SPEC §4) both come from here, so a
pipeline that writes the same file hashes the same, whatever file or `--set` it came from.
"""

from __future__ import annotations

import hashlib

import tomli_w

from npr_post.graph.pipeline import Pipeline


def pipeline_document(pipeline: Pipeline) -> dict:
    """The pipeline as a TOML document: every node in run order with every parameter."""
    nodes = {}
    for name in pipeline.order:
        spec = pipeline.nodes[name]
        node: dict = {"type": spec.type.name}
        inputs = {k: str(r) for k, r in spec.inputs.items()
                  if not (spec.type.input(k).default and str(r) == spec.type.input(k).default)}
        if inputs:
            node["inputs"] = inputs
        params = {p.name: list(v) if isinstance(v := spec.params[p.name], tuple) else v for p in spec.type.params}
        if params:
            node["params"] = params
        nodes[name] = node
    return {"pipeline": {"name": pipeline.name, "doc": pipeline.doc,
                         "outputs": {k: str(r) for k, r in pipeline.outputs.items()}}, "nodes": nodes}


def pipeline_toml(pipeline: Pipeline, comment: str = "") -> str:
    """A pipeline file that `npr-post stylize -p` accepts, every parameter written out."""
    return "".join(f"# {line}\n" for line in comment.splitlines()) + tomli_w.dumps(pipeline_document(pipeline))


def pipeline_hash(pipeline: Pipeline) -> str:
    """sha256 of the canonical TOML of the nodes, parameters and outputs (name and doc left out,
    and the order the outputs are listed in: they do not change a pixel; outputs are written by
    name, and the nodes are in run order already)."""
    document = pipeline_document(pipeline)
    document["pipeline"] = {"outputs": dict(sorted(document["pipeline"]["outputs"].items()))}
    return "sha256:" + hashlib.sha256(tomli_w.dumps(document).encode()).hexdigest()
