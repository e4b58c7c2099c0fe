"""Pipeline files (SPEC §3): strict parsing, validation, ordering, culling, lifetimes.

Plain Python, no GL: every problem of a file (and of `--set` overrides) is
collected as an `Issue` and raised together as one `PipelineError` before any
context exists. A valid pipeline becomes a `Plan`: the nodes that reach an
output, in execution order, with the step after which each texture is free.
"""

from __future__ import annotations

import difflib
import graphlib
import tomllib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from npr_post.core.errors import UsageError
from npr_post.core.gbuffer import ROLES
from npr_post.graph.node_types import NodeType
from npr_post.core.resources import resource_dir

SOURCE = "gbuffer"
_FORMAT_OF_COMPONENTS = {1: "float", 2: "vec2", 3: "vec3", 4: "vec4"}
# The implicit source's sockets: SPEC §2's roles, plus `view`, the unit vector from
# the surface toward the camera, derived per pixel from the camera (not stored).
GBUFFER_SOCKETS = {**{role: _FORMAT_OF_COMPONENTS[c] for role, (c, _) in ROLES.items()}, "view": "vec3"}

_TOP_KEYS = ("pipeline", "nodes")
_PIPELINE_KEYS = ("name", "doc", "outputs")
_NODE_KEYS = ("type", "inputs", "params")


@dataclass(frozen=True)
class Issue:
    """One problem: its kind, where it is, and what to do."""

    kind: str
    message: str
    node: str | None = None
    socket: str | None = None

    def __str__(self) -> str:
        where = ""
        if self.node:
            where = f"node '{self.node}'" + (f", '{self.socket}'" if self.socket else "") + ": "
        return where + self.message


class PipelineError(UsageError):
    def __init__(self, source: str, issues: list[Issue]):
        self.source = source
        self.issues = issues
        super().__init__("\n".join(self.lines()))

    def lines(self) -> list[str]:
        count = len(self.issues)
        head = f"{self.source}: {count} problem{'s' if count > 1 else ''}"
        return [f"{head}: {self.issues[0]}"] + [f"{self.source}: {issue}" for issue in self.issues[1:]]


@dataclass(frozen=True)
class Ref:
    """`node.socket`, or `gbuffer.role` for the implicit source."""

    node: str
    socket: str

    def __str__(self) -> str:
        return f"{self.node}.{self.socket}"


@dataclass
class NodeSpec:
    name: str
    type: NodeType
    inputs: dict[str, Ref]  # connected inputs (optional ones may be absent)
    params: dict  # every parameter, defaults filled in


@dataclass
class Step:
    node: NodeSpec
    release: list[Ref]  # textures free after this step


@dataclass
class Plan:
    steps: list[Step]
    outputs: dict[str, Ref]

    def peak_live_textures(self) -> int:
        """Most intermediate textures alive at once, with a pool reusing freed ones."""
        live = peak = 0
        for step in self.steps:
            internal = sum(len(stage.outputs) for stage in step.node.type.stages[:-1])  # freed when the node ends
            live += len(step.node.type.outputs)
            peak = max(peak, live + internal)
            live -= sum(1 for ref in step.release if ref.node != SOURCE)
        return peak


@dataclass
class Pipeline:
    name: str
    doc: str
    source: str
    nodes: dict[str, NodeSpec]
    outputs: dict[str, Ref]
    order: list[str] = field(default_factory=list)
    culled: list[str] = field(default_factory=list)

    def output_format(self, name: str) -> str:
        return format_of(self.nodes, self.outputs[name])

    def output_is_color(self, name: str) -> bool:
        ref = self.outputs[name]
        return ref.node != SOURCE and self.nodes[ref.node].type.output(ref.socket).color

    def plan(self) -> Plan:
        last_use: dict[Ref, int] = {}
        for index, name in enumerate(self.order):
            for ref in self.nodes[name].inputs.values():
                last_use[ref] = index
        final = set(self.outputs.values())
        steps = []
        for index, name in enumerate(self.order):
            node = self.nodes[name]
            release = [ref for ref, last in last_use.items() if last == index and ref not in final]
            # An output nobody reads is free as soon as it is written.
            release += [Ref(name, s.name) for s in node.type.outputs
                        if Ref(name, s.name) not in last_use and Ref(name, s.name) not in final]
            steps.append(Step(node, sorted(release, key=str)))
        return Plan(steps, dict(self.outputs))

    def only(self, outputs: list[str]) -> "Pipeline":
        """The same pipeline cut down to `outputs` and the nodes that feed them."""
        needed: set[str] = set()
        waiting = [self.outputs[name].node for name in outputs]  # (a stack: a chain of any length)
        while waiting:
            name = waiting.pop()
            if name != SOURCE and name not in needed:
                needed.add(name)
                waiting.extend(ref.node for ref in self.nodes[name].inputs.values())
        return Pipeline(self.name, self.doc, self.source, {n: s for n, s in self.nodes.items() if n in needed},
                        {name: self.outputs[name] for name in outputs}, [n for n in self.order if n in needed])

    def sources(self) -> set[str]:
        """The G-buffer roles the plan reads."""
        return {ref.socket for name in self.order for ref in self.nodes[name].inputs.values() if ref.node == SOURCE} | {
            ref.socket for ref in self.outputs.values() if ref.node == SOURCE}


def format_of(nodes: dict[str, NodeSpec], ref: Ref) -> str:
    if ref.node == SOURCE:
        return GBUFFER_SOCKETS[ref.socket]
    return nodes[ref.node].type.output(ref.socket).format


def suggest(word: str, choices) -> str:
    """' (did you mean …?)' for the closest of `choices`, or ''."""
    close = difflib.get_close_matches(str(word), list(choices), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def bundled_pipelines() -> dict[str, Path]:
    return {path.stem: path for path in sorted(resource_dir("pipelines").glob("*.toml"))}


def resolve_pipeline(name: str) -> Path:
    """A pipeline file by path, or a bundled pipeline by name (`-p toon`)."""
    path = Path(name)
    if path.is_file():
        return path
    bundled = bundled_pipelines()
    if name in bundled:
        return bundled[name]
    raise UsageError(f"no pipeline file '{name}' and no bundled pipeline of that name"
                     f"{suggest(name, bundled)}; bundled: {', '.join(bundled)}")


def load_pipeline(name: str, registry: dict[str, NodeType], overrides: list[str] = ()) -> Pipeline:
    """Read, validate and order a pipeline file against `registry` (type name → NodeType);
    raise PipelineError listing every problem."""
    path = resolve_pipeline(name)
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise PipelineError(str(path), [Issue("too-large", f"the file is {path.stat().st_size:,} bytes, over "
                                                               f"the {MAX_FILE_BYTES:,} a pipeline file may have")])
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise UsageError(f"cannot read pipeline '{path}': {exc}") from None
    return parse_pipeline(text, registry, str(path), overrides)


MAX_FILE_BYTES = 1 << 20  # a pipeline file is a few KB; this bounds the parser's work
MAX_NESTING = 16  # brackets and braces, and the parts of a dotted key
MAX_TABLES = 2000


def _check_shape(text: str, source: str) -> None:
    """Refuse, before the TOML parser sees it, a file that would make it work without end:
    too large, nested too deep (RecursionError), or too many or too deeply dotted tables
    (quadratic)."""
    if len(text) > MAX_FILE_BYTES:
        raise PipelineError(source, [Issue("too-large", f"the file is {len(text):,} characters, over the "
                                                        f"{MAX_FILE_BYTES:,} a pipeline file may have")])
    depth = deepest = tables = 0
    for line in text.splitlines():
        stripped = line.strip()
        if stripped.startswith("["):
            tables += 1
            head = stripped.split("]")[0]
            deepest = max(deepest, head.count(".") + 1)
        for char in line.split("#")[0]:
            if char in "[{":
                depth += 1
                deepest = max(deepest, depth)
            elif char in "]}":
                depth = max(0, depth - 1)
    if deepest > MAX_NESTING or tables > MAX_TABLES:
        raise PipelineError(source, [Issue("too-deep", f"the file nests {deepest} levels deep in {tables} tables; "
                                                       f"a pipeline file needs at most {MAX_NESTING} and "
                                                       f"{MAX_TABLES}")])


def parse_pipeline(text: str, registry: dict[str, NodeType], source: str = "<pipeline>",
                   overrides: list[str] = ()) -> Pipeline:
    _check_shape(text, source)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        message = str(exc)
        if "overwrite" in message or "duplicate" in message.lower():
            raise PipelineError(source, [Issue("duplicate", f"a key or table is defined twice: {message}")]) from None
        raise PipelineError(source, [Issue("syntax", f"not valid TOML: {message}")]) from None
    return _Validator(data, source, registry).run(list(overrides))


class _Validator:
    def __init__(self, data: dict, source: str, registry: dict[str, NodeType]):
        self.data, self.source, self.registry = data, source, registry
        self.issues: list[Issue] = []

    def add(self, kind: str, message: str, node=None, socket=None) -> None:
        self.issues.append(Issue(kind, message, node, socket))

    def run(self, overrides: list[str]) -> Pipeline:
        data = self.data
        for key in data:
            if key not in _TOP_KEYS:
                self.add("unknown-table", f"unknown table [{key}]{suggest(key, _TOP_KEYS)}; "
                         "expected [pipeline] and [nodes.*]")
        header = self._table(data.get("pipeline"), "[pipeline]")
        for key in header:
            if key not in _PIPELINE_KEYS:
                self.add("unknown-key", f"unknown key '{key}' in [pipeline]{suggest(key, _PIPELINE_KEYS)}")
        for key in ("name", "doc"):
            if key in header and not isinstance(header[key], str):
                self.add("bad-value", f"[pipeline] {key} must be a string, got {header[key]!r}")
        raw_nodes = self._table(data.get("nodes"), "[nodes]")
        if not raw_nodes:
            self.add("no-nodes", "the pipeline has no [nodes.*] tables")

        nodes: dict[str, NodeSpec] = {}
        raw_inputs: dict[str, dict] = {}
        for name, table in raw_nodes.items():
            spec = self._node(name, table, raw_inputs)
            if spec is not None:
                nodes[name] = spec
        self._apply_overrides(overrides, nodes, raw_nodes)
        for name, spec in nodes.items():
            self._connect(spec, raw_inputs.get(name, {}), nodes, raw_nodes)
        outputs = self._outputs(header.get("outputs"), nodes, raw_nodes)
        order, culled = self._order(nodes, outputs)
        if self.issues:
            raise PipelineError(self.source, self.issues)
        name = header.get("name") if isinstance(header.get("name"), str) else Path(self.source).stem
        doc = header.get("doc") if isinstance(header.get("doc"), str) else ""
        for dead in culled:
            del nodes[dead]
        return Pipeline(name, doc, self.source, nodes, outputs, order, culled)

    def _table(self, value, where: str) -> dict:
        if value is None:
            if where == "[pipeline]":
                self.add("missing", "no [pipeline] table (it holds name, doc and outputs)")
            return {}
        if not isinstance(value, dict):
            self.add("bad-value", f"{where} must be a table")
            return {}
        return value

    def _node(self, name: str, table, raw_inputs: dict) -> NodeSpec | None:
        if name == SOURCE:
            self.add("reserved-name", f"'{SOURCE}' is the implicit G-buffer source; rename this node", name)
            return None
        if not isinstance(table, dict):
            self.add("bad-value", "must be a table with type, inputs and params", name)
            return None
        for key in table:
            if key not in _NODE_KEYS:
                self.add("unknown-key", f"unknown key '{key}'{suggest(key, _NODE_KEYS)}", name)
        type_name = table.get("type")
        if not isinstance(type_name, str):
            self.add("missing", "no 'type' (one of: " + ", ".join(self.registry) + ")", name)
            return None
        node_type = self.registry.get(type_name)
        if node_type is None:
            self.add("unknown-type", f"unknown node type '{type_name}'{suggest(type_name, self.registry)}", name)
            return None
        params = node_type.defaults()
        raw_params = table.get("params", {})
        if not isinstance(raw_params, dict):
            self.add("bad-value", "'params' must be a table", name)
            raw_params = {}
        for key, value in raw_params.items():
            self._set_param(node_type, name, key, value, params)
        inputs = table.get("inputs", {})
        if not isinstance(inputs, dict):
            self.add("bad-value", "'inputs' must be a table of socket = \"node.socket\"", name)
            inputs = {}
        raw_inputs[name] = inputs
        return NodeSpec(name, node_type, {}, params)

    def _set_param(self, node_type: NodeType, node: str, key: str, value, params: dict) -> None:
        param = node_type.param(key)
        if param is None:
            names = [p.name for p in node_type.params]
            self.add("unknown-param", f"'{node_type.name}' has no parameter '{key}'{suggest(key, names)}"
                     f" (parameters: {', '.join(names) or 'none'})", node, key)
            return
        problem = param.check(value)
        if problem:
            kind = "out-of-range" if "out of range" in problem else "bad-value"
            self.add(kind, f"parameter '{key}': {problem}", node, key)
            return
        params[key] = param.normalise(value)

    def _apply_overrides(self, overrides: list[str], nodes: dict, raw_nodes: dict) -> None:
        for text in overrides:
            target, sep, raw = text.partition("=")
            node, dot, key = target.strip().partition(".")
            if not sep or not dot or not key:
                self.add("bad-override", f"--set '{text}': expected node.param=value")
                continue
            if node not in nodes:
                if node not in raw_nodes:
                    self.add("unknown-node", f"--set '{text}': no node '{node}'{suggest(node, raw_nodes)}")
                continue
            try:
                value = tomllib.loads(f"value = {raw}")["value"]
            except tomllib.TOMLDecodeError:
                value = raw  # a bare word: let the parameter check say what it expected
            self._set_param(nodes[node].type, node, key, value, nodes[node].params)

    def _reference(self, text, nodes: dict, raw_nodes: dict, node=None, socket=None) -> Ref | None:
        if not isinstance(text, str) or "." not in text:
            self.add("bad-reference", f"expected \"node.socket\", got {text!r}", node, socket)
            return None
        target, _, out = text.partition(".")
        if target == SOURCE:
            if out not in GBUFFER_SOCKETS:
                self.add("unknown-socket", f"'{text}': the G-buffer has no '{out}'{suggest(out, GBUFFER_SOCKETS)}"
                         f" (it has: {', '.join(GBUFFER_SOCKETS)})", node, socket)
                return None
            return Ref(SOURCE, out)
        if target not in nodes:
            if target not in raw_nodes:  # a node that failed to parse was reported already
                self.add("unknown-node", f"'{text}': no node '{target}'{suggest(target, list(raw_nodes) + [SOURCE])}",
                         node, socket)
            return None
        node_type = nodes[target].type
        if node_type.output(out) is None:
            names = [s.name for s in node_type.outputs]
            self.add("unknown-socket", f"'{text}': '{node_type.name}' has no output '{out}'{suggest(out, names)}"
                     f" (outputs: {', '.join(names)})", node, socket)
            return None
        return Ref(target, out)

    def _connect(self, spec: NodeSpec, raw: dict, nodes: dict, raw_nodes: dict) -> None:
        node_type = spec.type
        for key, text in raw.items():
            socket = node_type.input(key)
            if socket is None:
                names = [s.name for s in node_type.inputs]
                self.add("unknown-socket", f"'{node_type.name}' has no input '{key}'{suggest(key, names)}"
                         f" (inputs: {', '.join(names)})", spec.name, key)
                continue
            ref = self._reference(text, nodes, raw_nodes, spec.name, key)
            if ref is None:
                continue
            found = format_of(nodes, ref)
            if found != socket.format:
                self.add("format-mismatch", f"input '{key}' takes {socket.format}, but '{ref}' is {found}",
                         spec.name, key)
                continue
            spec.inputs[key] = ref
        for socket in node_type.inputs:
            if socket.name in raw:
                continue
            if socket.default:
                target, _, out = socket.default.partition(".")
                spec.inputs[socket.name] = Ref(target, out)
            elif not socket.optional:
                self.add("missing-input", f"input '{socket.name}' ({socket.format}: {socket.doc}) is not connected",
                         spec.name, socket.name)

    def _outputs(self, raw, nodes: dict, raw_nodes: dict) -> dict[str, Ref]:
        if raw is None:
            self.add("missing", "[pipeline] has no 'outputs' (e.g. outputs = { color = \"composite.color\" })")
            return {}
        if not isinstance(raw, dict) or not raw:
            self.add("bad-value", "'outputs' must be a non-empty table of name = \"node.socket\"")
            return {}
        outputs = {}
        for name, text in raw.items():
            ref = self._reference(text, nodes, raw_nodes)
            if ref is not None and ref.node == SOURCE and ref.socket == "view":
                self.add("bad-reference", f"output '{name}': gbuffer.view is computed inside nodes, not stored; "
                         "it cannot be an output")
            elif ref is not None:
                outputs[name] = ref
        counts = Counter(outputs.values())
        for ref, count in counts.items():
            if count > 1:
                names = sorted(n for n, r in outputs.items() if r == ref)
                self.add("duplicate-output", f"outputs {', '.join(names)} all name '{ref}'; keep one")
        return outputs

    def _order(self, nodes: dict[str, NodeSpec], outputs: dict[str, Ref]) -> tuple[list[str], list[str]]:
        """Topological order (graphlib) of the nodes that reach an output, ties broken by name
        so that a file's order never matters; nodes that reach none are culled. A cycle, among
        reached or culled nodes, is an issue that prints its path."""
        reached: set[str] = set()
        stack = sorted({ref.node for ref in outputs.values() if ref.node != SOURCE})
        while stack:
            name = stack.pop()
            if name not in reached:
                reached.add(name)
                stack.extend(ref.node for ref in nodes[name].inputs.values() if ref.node != SOURCE)
        culled = sorted(set(nodes) - reached)
        order: list[str] = []
        for group in (sorted(reached), culled):
            graph = {name: {ref.node for ref in nodes[name].inputs.values() if ref.node != SOURCE} & set(group)
                     for name in group}
            sorter = graphlib.TopologicalSorter(graph)
            try:
                sorter.prepare()
            except graphlib.CycleError as exc:
                cycle = list(reversed(exc.args[1]))  # graphlib lists it from the end back to the start
                self.add("cycle", "cycle: " + " -> ".join(cycle), cycle[0])
                continue
            while group is not culled and sorter.is_active():
                ready = sorted(sorter.get_ready())
                order.extend(ready)
                sorter.done(*ready)
        return order, culled
