"""What `npr-post serve`'s page shows and accepts, as plain data: no GL, no HTTP.

    >>> schema = pipeline_schema(pipeline, views=["color", "edges", "depth"])
    >>> tuned = apply_settings(pipeline, {"edges.depth_threshold": 0.05, "toon.levels": 3})

The page's controls are generated from the node declarations (`Param`: kind, default,
range, doc), so nothing about a parameter is written twice. A setting is
`{"node.param": value}` over the pipeline as loaded; `apply_settings` checks every one with
the same `Param.check` a pipeline file goes through, so what the page may ask for is
exactly what `stylize -p` accepts, and a bad request is one line that says what was wrong.
"""

from __future__ import annotations

import math
from dataclasses import replace

from npr_post.core.errors import UsageError
from npr_post.graph.node_types import RAMP_STOPS, Param
from npr_post.graph.pipeline import SOURCE, Pipeline, Ref, suggest

# A range spans decades when its top is this many times its bottom (or, for a range from 0,
# this many times the default): such a slider moves in log steps, so that the small values
# where most looks live get most of its travel.
LOG_SPAN = 100.0
# A log slider from 0 starts at this share of its top (the slider's left end still gives 0).
LOG_FLOOR_SHARE = 1e-4
# Sliders need ends: an open range is shown this far around the default.
OPEN_SPAN = 10.0
MAX_SETTINGS = 256  # more "node.param" keys than any pipeline has: a request this big is malformed


class SettingError(UsageError):
    """A request's settings are malformed, unknown or out of range (one line, HTTP 400)."""


def slider(param: Param, default) -> dict:
    """How a number parameter's slider moves: {min, max, log, step}."""
    low, high = param.low, param.high
    base = abs(float(default)) or 1.0
    if low is None:
        low = -OPEN_SPAN * base if high is None or high > 0 else high - OPEN_SPAN * base
    if high is None:
        high = max(low, 0.0) + OPEN_SPAN * base
    log = False
    if low >= 0 and high > 0:
        bottom = low if low > 0 else (float(default) if default and default > 0 else high * LOG_FLOOR_SHARE)
        log = high / bottom >= LOG_SPAN
    step = 1 if param.kind == "int" else 0
    return {"min": float(low), "max": float(high), "log": log, "step": step,
            "floor": (low if low > 0 else high * LOG_FLOOR_SHARE) if log else None}


def param_schema(param: Param, value) -> dict:
    """One control: the parameter's declaration and the value the pipeline gives it."""
    entry = {"name": param.name, "kind": param.kind, "doc": param.doc, "range": param.describe_range(),
             "value": _plain(value), "type_default": _plain(param.normalise(param.default))}
    if param.kind in ("float", "int"):
        entry.update(slider(param, value))
    if param.kind == "ramp":
        entry["max_stops"] = RAMP_STOPS
    return entry


def pipeline_schema(pipeline: Pipeline, views: list[str]) -> dict:
    """The page's controls, grouped by node in run order, and the views it can show."""
    nodes = []
    for name in pipeline.order:
        spec = pipeline.nodes[name]
        nodes.append({"name": name, "type": spec.type.name, "doc": spec.type.doc,
                      "params": [param_schema(p, spec.params[p.name]) for p in spec.type.params]})
    return {"pipeline": pipeline.name, "doc": pipeline.doc, "nodes": nodes, "views": views}


def apply_settings(pipeline: Pipeline, settings) -> Pipeline:
    """`pipeline` with `settings` ({"node.param": value}) applied; raises SettingError naming
    the first setting that is not a parameter of the pipeline or not a valid value for it."""
    if not isinstance(settings, dict):
        raise SettingError(f"settings must be an object of \"node.param\": value, got {type(settings).__name__}")
    if len(settings) > MAX_SETTINGS:
        raise SettingError(f"{len(settings)} settings: at most {MAX_SETTINGS}")
    changed: dict[str, dict] = {}
    for key, value in settings.items():
        node, dot, name = str(key).partition(".")
        spec = pipeline.nodes.get(node)
        if not dot and spec is not None:
            raise SettingError(f"'{key}' is a node: name one of its parameters, \"{node}.PARAM\" "
                               f"({', '.join(p.name for p in spec.type.params)})")
        if not dot or spec is None:
            raise SettingError(f"'{key}': no node '{node}' in pipeline '{pipeline.name}'"
                               f"{suggest(node, pipeline.nodes)} (expected \"node.param\")")
        param = spec.type.param(name)
        if param is None:
            names = [p.name for p in spec.type.params]
            raise SettingError(f"'{key}': '{spec.type.name}' has no parameter '{name}'{suggest(name, names)}")
        problem = param.check(value)
        if problem is None and isinstance(value, float) and not math.isfinite(value):
            problem = f"{value!r} is not a finite number"
        if problem:
            raise SettingError(f"'{key}': {problem}")
        changed.setdefault(node, {})[name] = param.normalise(value)
    if not changed:
        return pipeline
    nodes = {name: replace(spec, params={**spec.params, **changed[name]}) if name in changed else spec
             for name, spec in pipeline.nodes.items()}
    return replace(pipeline, nodes=nodes)


def settings_of(pipeline: Pipeline, base: Pipeline) -> dict:
    """The {"node.param": value} that turn `base` into `pipeline` (what the URL holds)."""
    return {f"{name}.{key}": _plain(value) for name, spec in pipeline.nodes.items()
            for key, value in spec.params.items() if base.nodes[name].params[key] != value}


def view_pipeline(pipeline: Pipeline, view: str, roles) -> Pipeline:
    """The pipeline cut down to one view: a named output (and the nodes that feed it), or a
    G-buffer role of `roles` shown as it is."""
    if view in pipeline.outputs:
        return pipeline.only([view])
    if view in roles:
        return Pipeline(pipeline.name, pipeline.doc, pipeline.source, {}, {view: Ref(SOURCE, view)}, [])
    choices = [*pipeline.outputs, *roles]
    raise SettingError(f"no view '{view}'{suggest(view, choices)} (views: {', '.join(choices)})")


def _plain(value):
    """Tuples (colours, ramps) as lists, for JSON."""
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value
