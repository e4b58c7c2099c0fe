"""Node declarations: what a node is, independent of how it runs.

A node type names its GLSL function, its input and output sockets and its typed
parameters. The executor (npr_post/gpu/executor.py) binds textures and uniforms by
these names and calls the GLSL function `void <type>(inputs…, params…, out outputs…)`
in declaration order; `check_glsl_signature` proves the shader agrees, so no
name is kept in sync by a comment. Each type also names its CPU twin, a numpy
function with the same formula: `cpu(inputs, params, frame) -> outputs`.

Plain Python: nothing here imports moderngl.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from typing import Callable

# Socket formats (their names are the GLSL types) → components. vec3 travels in an
# RGBA texture (RGB32F is not guaranteed renderable in GL 4.5).
FORMATS = {"float": 1, "vec2": 2, "vec3": 3, "vec4": 4}

# Parameter kinds → their GLSL uniform types. A ramp is an array of RAMP_STOPS vec4 stops
# (position, r, g, b): the stops given, then padding at position RAMP_PADDING; an empty ramp
# (off) is RAMP_STOPS stops at position −1.
PARAM_KINDS = {"float": "float", "int": "int", "color": "vec3", "bool": "bool", "ramp": "vec4"}
RAMP_STOPS = 8
RAMP_PADDING = 2.0


def ramp_uniform(stops) -> list[tuple[float, float, float, float]]:
    """A ramp parameter's stops as the RAMP_STOPS vec4 the shader reads."""
    stops = [tuple(float(v) for v in stop) for stop in stops]
    if not stops:
        return [(-1.0, 0.0, 0.0, 0.0)] * RAMP_STOPS
    return stops + [(RAMP_PADDING, *stops[-1][1:])] * (RAMP_STOPS - len(stops))


@dataclass(frozen=True)
class Socket:
    name: str
    format: str
    doc: str
    optional: bool = False  # unconnected, it reads `default` if set, else 0 in every component
    default: str | None = None  # a reference such as "gbuffer.coverage"
    # A sampled input is read at neighbouring pixels: it is no function argument; the
    # generated shader defines `<type> <name>_at(ivec2 offset)` for it instead.
    sampled: bool = False
    # An output holding linear RGB(A) colour (written with sRGB to PNG, premultiplied to EXR);
    # other outputs are data and are written as they are.
    color: bool = False
    # An optional input that, unconnected, reads this parameter instead of 0 (a per-pixel
    # override of a parameter: toon's `albedo` input replaces `base_color`).
    fallback: str | None = None


@dataclass(frozen=True)
class Stage:
    """One pass of a node that needs several (a neighbourhood op reading its own result).

    `reads` names node inputs or earlier passes' outputs.
    """

    function: str
    reads: tuple[str, ...]
    outputs: tuple[Socket, ...]
    # The parameters the pass reads (its GLSL arguments); None: all of them. A pass that
    # reads none gives the same result for every setting, so a sweep can keep it.
    params: tuple[str, ...] | None = None
    # A pass with no per-pixel form (connected components): `host(inputs, params, frame) ->
    # outputs` runs on numpy arrays of its reads, read back, and its outputs go up as textures.
    # It has no GLSL function; it is a GPU pass of its own, and nothing joins it. Never a
    # node's last pass (NodeType checks): a shader makes the node's outputs.
    host: Callable | None = field(default=None, compare=False)
    # Sampled sockets (read at neighbours by other passes) this pass reads only at its own pixel:
    # they are function arguments here, and the pass can join the GPU pass that computes them
    # (sobel_edges' core joins its gradient's; npr_post.graph.fusion).
    at_pixel: tuple[str, ...] = ()
    # A pass its readers can do without: they then compute its values themselves, told by
    # NPR_COMPUTED_<OUTPUT> = 0. Left out in a sweep (fusion's `sweep`, where it would be a pass
    # of its own) and where left_out(params, height) says so (sobel_edges' core where the
    # widening reads few taps, for an image `height` pixels high).
    left_out: Callable | None = field(default=None, compare=False)
    # How far the pass reads its sampled inputs: reach(params, height) -> the largest |offset|
    # (texels) of its `<name>_at` reads (a `<name>_gather` reads one texel less far than its
    # corner's ±0.5 rounds to). None: not declared, and the pass runs over the whole image
    # (npr_post.core.bbox: a declared reach lets it run inside its inputs' bbox grown by it).
    reach: Callable | None = field(default=None, compare=False)

    def param_names(self, node: "NodeType") -> list[str]:
        return [p.name for p in node.params] if self.params is None else list(self.params)

    def samples(self, node: "NodeType", name: str) -> bool:
        """Whether this pass reads its input `name` at neighbouring pixels (`<name>_at`)."""
        return node.socket(name).sampled and name not in self.at_pixel


@dataclass(frozen=True)
class Param:
    name: str
    kind: str  # a PARAM_KINDS key
    default: object
    doc: str
    low: float | None = None
    high: float | None = None

    def describe_range(self) -> str:
        if self.kind == "color":
            return "each component in [0, 1]"
        if self.kind == "ramp":
            return f"0 to {RAMP_STOPS} stops [position, r, g, b], positions rising in [0, 1], colours in [0, 1]"
        if self.low is None and self.high is None:
            return "any"
        low = "-inf" if self.low is None else f"{self.low:g}"
        high = "inf" if self.high is None else f"{self.high:g}"
        return f"[{low}, {high}]"

    def check(self, value) -> str | None:
        """None if `value` is valid for this parameter, else what is wrong."""
        if self.kind == "bool":
            return None if isinstance(value, bool) else f"expected true or false, got {value!r}"
        if self.kind == "ramp":
            return _check_ramp(value)
        if self.kind == "color":
            ok = (isinstance(value, (list, tuple)) and len(value) == 3
                  and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in value))
            if not ok:
                return f"expected a colour [r, g, b], got {value!r}"
            if not all(0.0 <= c <= 1.0 for c in value):
                return f"colour {list(value)} is out of range: {self.describe_range()}"
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return f"expected {'a whole number' if self.kind == 'int' else 'a number'}, got {value!r}"
        if self.kind == "int" and not (isinstance(value, int) or float(value).is_integer()):
            return f"expected a whole number, got {value!r}"
        below = self.low is not None and value < self.low
        above = self.high is not None and value > self.high
        if value != value or below or above:
            return f"{value!r} is out of range {self.describe_range()}"
        return None

    def normalise(self, value):
        if self.kind == "int":
            return int(value)
        if self.kind == "float":
            return float(value)
        if self.kind == "color":
            return tuple(float(c) for c in value)
        if self.kind == "ramp":
            return tuple(tuple(float(v) for v in stop) for stop in value)
        return bool(value)


def _check_ramp(value) -> str | None:
    def number(v):
        return isinstance(v, (int, float)) and not isinstance(v, bool) and v == v

    if not isinstance(value, (list, tuple)) or len(value) > RAMP_STOPS or not all(
            isinstance(stop, (list, tuple)) and len(stop) == 4 and all(number(v) for v in stop) for stop in value):
        return (f"expected a ramp: a list of up to {RAMP_STOPS} stops [position, r, g, b], e.g. "
                f"[[0.0, 0.1, 0.1, 0.3], [0.5, 0.9, 0.6, 0.4]], got {value!r}")
    positions = [stop[0] for stop in value]
    if not all(0.0 <= p <= 1.0 for p in positions) or any(b < a for a, b in zip(positions, positions[1:])):
        return f"ramp positions {positions} must rise from 0 to 1"
    if not all(0.0 <= c <= 1.0 for stop in value for c in stop[1:]):
        return "ramp colours are out of range: each component in [0, 1]"
    return None


@dataclass(frozen=True)
class Tolerance:
    """How far the GPU may be from the CPU twin on one output (the test oracle's table).

    Every component must satisfy |gpu − cpu| ≤ atol + rtol·|cpu|, except on at most
    `boundary_share` of the pixels, and only pixels beside a decision boundary (where the
    twin's output jumps between neighbours: a band or stroke edge, where one rounding
    step picks either side) may use that budget. `source` says where the numbers come from.
    """

    atol: float
    rtol: float = 0.0
    boundary_share: float = 0.0
    source: str = ""


@dataclass(frozen=True)
class NodeType:
    name: str
    doc: str
    inputs: tuple[Socket, ...]
    outputs: tuple[Socket, ...]
    params: tuple[Param, ...]
    cpu: Callable = field(compare=False)
    shader: str = ""  # GLSL file in shaders/, default "<name>.glsl"
    # The passes of a node that needs several, in order; the last is the function named
    # after the node and writes `outputs`. Empty: one pass reading every input.
    stages: tuple[Stage, ...] = ()
    # Constants the shader shares with the CPU twin, emitted as `#define NAME value`
    # before the node's GLSL: one source for both.
    defines: dict = field(default_factory=dict, compare=False)
    # Compile-time constants from the parameters and the image height, emitted as
    # `#define`s like `defines`: `specialize(params, height, objects) -> {NAME: value}`, with
    # `objects` the number of objects the G-buffer holds (1, or 2 for more). A loop bound
    # known when the shader compiles is unrolled; each distinct value compiles once.
    specialize: Callable | None = field(default=None, compare=False)
    # For a line-drawing node: `line_widths(params, height)` → the widths in pixels of the kinds of
    # line it draws (sobel_edges: depth, crease, id), which scoring needs (tools/edge_metrics.py).
    line_widths: Callable | None = field(default=None, compare=False)
    # For a node that reads the silhouette and has a say in how it is drawn: `silhouette(params)`
    # → (width, by_depth), the width it redraws the silhouette at ('6', as --silhouette-width;
    # None: the camera's) and its width by depth ((near_depth, far_depth, far_width) or None), so
    # a mesh input's silhouette pass draws it so (tools/inputs.py mesh_silhouette).
    silhouette: Callable | None = field(default=None, compare=False)
    # GPU against twin, by output name: what the tests allow (see Tolerance).
    tolerance: dict = field(default_factory=dict, compare=False)
    # A wiring of every input to G-buffer roles (`{"ndotl": "gbuffer.ndotl"}`): what the
    # tests, the benchmarks and `npr-post nodes` use to run the node on its own.
    example: dict = field(default_factory=dict, compare=False)
    # A single-pass node's Stage.reach: how far it reads its sampled inputs (None: not declared).
    reach: Callable | None = field(default=None, compare=False)
    # An input where whose 0 (every component) the node's outputs are 0 too, whatever the
    # pixel's position (toon, gooch and hatching premultiply by their `coverage`; highlights
    # keeps a `base` of 0): fed the G-buffer's coverage, 0 outside every bbox, or another such
    # output, the node may look at the position and still be bounded (npr_post.core.bbox).
    zero_where: str | None = None

    def __post_init__(self):
        # A node's outputs come from a shader (the executor encodes PNG colour there and reads
        # outputs back from textures a GPU pass wrote), so a host pass is never the last.
        if self.stages and self.stages[-1].host is not None:
            raise ValueError(f"node type {self.name}: its last pass runs on the host; a GPU pass must follow it")

    @property
    def shader_file(self) -> str:
        return self.shader or f"{self.name}.glsl"

    def input(self, name: str) -> Socket | None:
        return next((s for s in self.inputs if s.name == name), None)

    def output(self, name: str) -> Socket | None:
        return next((s for s in self.outputs if s.name == name), None)

    def param(self, name: str) -> Param | None:
        return next((p for p in self.params if p.name == name), None)

    def passes(self) -> list[Stage]:
        """Every pass in order; the last writes the node's outputs."""
        return list(self.stages) or [Stage(self.name, tuple(s.name for s in self.inputs), self.outputs,
                                           reach=self.reach)]

    def socket(self, name: str) -> Socket:
        """A node input or a stage output, by name."""
        found = self.input(name) or next((o for st in self.stages for o in st.outputs if o.name == name), None)
        if found is None:
            raise KeyError(name)
        return found

    def defaults(self) -> dict:
        return {p.name: p.normalise(p.default) for p in self.params}

    def describe(self) -> dict:
        """Everything `npr-post nodes` shows, as plain data."""
        return {
            "type": self.name,
            "doc": self.doc,
            "inputs": [{"name": s.name, "format": s.format, "doc": s.doc, "optional": s.optional} for s in self.inputs],
            "outputs": [{"name": s.name, "format": s.format, "doc": s.doc} for s in self.outputs],
            "params": [{"name": p.name, "kind": p.kind, "default": p.default, "range": p.describe_range(),
                        "doc": p.doc} for p in self.params],
            "example": dict(self.example),
        }

    def example_toml(self, node_name: str = "n") -> str:
        """A one-node pipeline file running this node on `example`'s wiring, every output exposed."""
        outputs = ", ".join(f'{s.name} = "{node_name}.{s.name}"' for s in self.outputs)
        inputs = ", ".join(f'{k} = "{v}"' for k, v in self.example.items())
        return (f'[pipeline]\nname = "{self.name}"\noutputs = {{ {outputs} }}\n\n'
                f'[nodes.{node_name}]\ntype = "{self.name}"\ninputs = {{ {inputs} }}\n')


def glsl_signature(node: NodeType, stage: Stage) -> list[tuple[str, str, str]]:
    """The (qualifier, GLSL type, name) list a pass's GLSL function must have:
    its per-pixel reads, every parameter, then its outputs."""
    reads = [node.socket(name) for name in stage.reads]
    args = [("in", s.format, s.name) for s in reads if not stage.samples(node, s.name)]
    args += [("in", PARAM_KINDS[node.param(name).kind], name + (f"[{RAMP_STOPS}]" if node.param(name).kind == "ramp"
                                                                   else "")) for name in stage.param_names(node)]
    args += [("out", s.format, s.name) for s in stage.outputs]
    return args


def check_glsl_signature(node: NodeType, source: str) -> str | None:
    """None if `source` defines every pass's function as declared, else the difference."""
    for stage in node.passes():
        if stage.host is not None:
            continue
        match = re.search(rf"\bvoid\s+{re.escape(stage.function)}\s*\(([^)]*)\)", source)
        if not match:
            return f"{node.shader_file} defines no function 'void {stage.function}(...)'"
        found = []
        for arg in match.group(1).split(","):
            words = arg.split()
            if len(words) == 2:
                words = ["in", *words]
            if words:
                found.append(tuple(words))
        expected = glsl_signature(node, stage)
        if found != expected:
            return (f"{node.shader_file}: {stage.function}({', '.join(' '.join(a) for a in found)}) does not match "
                    f"the declaration ({', '.join(' '.join(a) for a in expected)})")
    return None
