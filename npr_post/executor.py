"""Runs a pipeline `Plan` on the GPU: one generic executor for every per-pixel node.

For each node it generates a fragment shader around the node's GLSL function —
fetch each input (texture + swizzle, a derived value, or a neutral constant),
call `void <type>(inputs…, params…, out outputs…)`, write each output to its own
render target — compiles it once per process, and binds textures and uniforms
by the declared names. Intermediate textures come from a pool keyed by size and
components and go back after their last consumer. Nothing is read back between
nodes.
"""

from __future__ import annotations

import logging
from collections import defaultdict
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np

from .errors import GLContextError, InputError, UsageError
from .gbuffer import Frame, GBuffer
from .gbuffer_pass import LAYOUT, GBufferTargets, check_size, pack_targets, select_components
from .gl_context import bind_idle_framebuffer, float_texture
from .node_types import FORMATS, PARAM_KINDS, NodeType, Stage
from .pipeline import SOURCE, Plan, Ref
from .resources import expand_includes, shader_source

log = logging.getLogger("npr_post")

# Texture components that hold each socket format (vec3 rides in RGBA).
TEXTURE_COMPONENTS = {"float": 1, "vec2": 2, "vec3": 4, "vec4": 4}
_SWIZZLE = {"float": "x", "vec2": "xy", "vec3": "xyz", "vec4": "xyzw"}
_PAD = {"float": "vec4({}, 0.0, 0.0, 1.0)", "vec2": "vec4({}, 0.0, 1.0)", "vec3": "vec4({}, 1.0)", "vec4": "{}"}
# G-buffer sockets computed in the shader instead of read from a texture.
DERIVED = {"view": "npr_view_vector(uv)"}


@dataclass
class TextureValue:
    """A socket's value on the GPU: a texture and the components that hold it."""

    texture: object
    swizzle: str


@dataclass
class GpuGBuffer:
    """The G-buffer as textures, by role, with the frame uniforms of its camera."""

    frame: Frame
    roles: dict[str, TextureValue]
    owned: list = field(default_factory=list)  # textures uploaded for it, released with it

    @property
    def size(self) -> tuple[int, int]:
        return self.frame.width, self.frame.height

    def release(self) -> None:
        for texture in self.owned:
            texture.release()
        self.owned.clear()


def from_targets(targets: GBufferTargets, frame: Frame) -> GpuGBuffer:
    """Wrap the G-buffer pass's render targets (no copy, no read-back)."""
    roles = {role: TextureValue(targets.textures[target], swizzle) for role, (target, swizzle) in LAYOUT.items()}
    if targets.has_silhouette:
        roles["silhouette"] = TextureValue(targets.silhouette, "x")
    return GpuGBuffer(frame, roles)


def upload_gbuffer(ctx, gbuffer: GBuffer) -> GpuGBuffer:
    """Upload a CPU G-buffer once, in the same layout the pass renders."""
    width, height = gbuffer.size
    try:
        check_size(ctx, width, height)
    except UsageError as exc:
        raise InputError(f"the G-buffer cannot be uploaded: {exc}") from None
    owned = []
    textures = {}
    for name, plane in pack_targets(gbuffer).items():
        textures[name] = float_texture(ctx, (width, height), 4, plane)
        owned.append(textures[name])
    roles = {role: TextureValue(textures[target], swizzle) for role, (target, swizzle) in LAYOUT.items()}
    if gbuffer.silhouette is not None:
        texture = float_texture(ctx, (width, height), 1, gbuffer.silhouette)
        owned.append(texture)
        roles["silhouette"] = TextureValue(texture, "x")
    return GpuGBuffer(Frame.of(gbuffer), roles, owned)


class TexturePool:
    """Textures keyed by (size, components); released ones are handed out again."""

    def __init__(self, ctx):
        self.ctx = ctx
        self._free: dict[tuple, list] = defaultdict(list)
        self.live = 0
        self.peak = 0
        self.created = 0

    def acquire(self, size: tuple[int, int], components: int):
        free = self._free[(size, components)]
        if free:
            texture = free.pop()
        else:
            texture = float_texture(self.ctx, size, components)
            self.created += 1
        self.live += 1
        self.peak = max(self.peak, self.live)
        return texture

    def release(self, texture) -> None:
        self.live -= 1
        self._free[(texture.size, texture.components)].append(texture)

    def clear(self) -> None:
        for textures in self._free.values():
            for texture in textures:
                texture.release()
        self._free.clear()


@dataclass
class _Binding:
    """How the generated shader gets one input: a texture, a derived value or a constant."""

    kind: str  # "texture", "derived" or "constant"
    swizzle: str = ""  # components, for a texture; the DERIVED name, for a derived value
    sampler: str = ""  # the sampler uniform; sockets reading one texture share it


def generate_source(node_type: NodeType, stage: Stage, bindings: dict[str, _Binding]) -> str:
    """The fragment shader that runs one pass of `node_type` once per pixel."""
    head = ["#version 450 core", "in vec2 uv;", '#include "common.glsl"']
    body = []
    for name in stage.reads:
        socket = node_type.socket(name)
        glsl = socket.format
        binding = bindings[name]
        if binding.kind == "texture":
            # One sampler per texture: reads of the same texel by two sockets (depth and
            # normal share a target) become one fetch the compiler can merge.
            if f"uniform sampler2D {binding.sampler};" not in head:
                head.append(f"uniform sampler2D {binding.sampler};")
            fetch = f"texture({binding.sampler}, uv).{binding.swizzle}"
            sampled = f"texture({binding.sampler}, uv + vec2(offset) / u_size).{binding.swizzle}"
        elif binding.kind == "derived":
            fetch = sampled = DERIVED[binding.swizzle]
        else:
            fetch = sampled = f"{glsl}(0.0)"
        if socket.sampled:
            head.append(f"{glsl} {name}_at(ivec2 offset) {{ return {sampled}; }}")
        else:
            body.append(f"    {glsl} i_{name} = {fetch};")
    # Every pass's function is in the node's one GLSL file: the sampled sockets other
    # passes read get helpers here too, reading 0, so that the file compiles.
    others = [*node_type.inputs, *(o for st in node_type.stages[:-1] for o in st.outputs)]
    for socket in others:
        if socket.sampled and socket.name not in stage.reads:
            glsl = socket.format
            head.append(f"{glsl} {socket.name}_at(ivec2 offset) {{ return {glsl}(0.0); }}")
    for param in node_type.params:
        head.append(f"uniform {PARAM_KINDS[param.kind]} p_{param.name};")
    for name, value in node_type.defines.items():
        head.append(f"#define {name} {value}")
    head.append(f'#include "{node_type.shader_file}"')
    stage_params = stage.param_names(node_type)
    for location, socket in enumerate(stage.outputs):
        head.append(f"layout(location = {location}) out vec4 out_{socket.name};")
        body.append(f"    {socket.format} o_{socket.name};")
    args = [f"i_{n}" for n in stage.reads if not node_type.socket(n).sampled]
    args += [f"p_{name}" for name in stage_params] + [f"o_{s.name}" for s in stage.outputs]
    body.append(f"    {stage.function}({', '.join(args)});")
    for socket in stage.outputs:
        body.append(f"    out_{socket.name} = {_PAD[socket.format].format('o_' + socket.name)};")
    return expand_includes("\n".join(head + ["", "void main() {"] + body + ["}"]))


_programs: dict[tuple[int, str], tuple] = {}


def _program(ctx, source: str):
    """Compile a generated shader once per process; returns (program, vertex array)."""
    key = (id(ctx), source)
    if key not in _programs:
        try:
            program = ctx.program(vertex_shader=shader_source("fullscreen.vert"), fragment_shader=source)
        except Exception as exc:
            raise GLContextError(f"a node shader failed to compile: {str(exc).strip().splitlines()[-1]}") from exc
        if "clip_depth" in program:
            program["clip_depth"].value = 0.0
        _programs[key] = (program, ctx.vertex_array(program, []))
    return _programs[key]


class Executor:
    """Runs plans on one context; keeps its texture pool between runs."""

    def __init__(self, ctx):
        self.ctx = ctx
        self.pool = TexturePool(ctx)
        self._framebuffers: dict[tuple, object] = {}
        self._checked_out: list[TextureValue] = []
        self._stage_cache: dict | None = None  # see reusing_parameter_free_passes

    def run(self, plan: Plan, gbuffer: GpuGBuffer) -> dict[str, TextureValue]:
        """Execute every step; returns the pipeline outputs (their textures stay checked out
        of the pool until `release_outputs`)."""
        missing, absent_optional = set(), set()
        for step in plan.steps:
            for socket, ref in step.node.inputs.items():
                if _absent(ref, gbuffer):
                    optional = step.node.type.input(socket).optional
                    (absent_optional if optional else missing).add((ref.socket, f"{step.node.name}.{socket}"))
        missing |= {(ref.socket, name) for name, ref in plan.outputs.items()
                    if ref.node == SOURCE and ref.socket not in gbuffer.roles}
        if missing:
            roles = sorted({role for role, _ in missing})
            raise InputError(f"the input has no {', '.join(roles)} (the pipeline needs "
                             f"{'them' if len(roles) > 1 else 'it'})")
        for role, where in sorted(absent_optional):
            log.warning("warning: the input has no %s: %s reads 0", role, where)
        values: dict[Ref, TextureValue] = {}
        pooled: set[int] = set()
        for step in plan.steps:
            self._run_node(step.node, gbuffer, values, pooled)
            for ref in step.release:
                value = values.pop(ref, None)
                if value is not None and id(value.texture) in pooled:
                    pooled.discard(id(value.texture))
                    self.pool.release(value.texture)
        error = self.ctx.error
        if error != "GL_NO_ERROR":
            raise GLContextError(f"a pipeline pass failed with {error}")
        outputs = {}
        for name, ref in plan.outputs.items():
            outputs[name] = values[ref] if ref.node != SOURCE else gbuffer.roles[ref.socket]
        self._checked_out = [v for v in outputs.values() if id(v.texture) in pooled]
        return outputs

    def release_outputs(self) -> None:
        """Return the last run's output textures to the pool."""
        for value in self._checked_out:
            self.pool.release(value.texture)
        self._checked_out = []

    def _run_node(self, node, gbuffer: GpuGBuffer, values: dict, pooled: set) -> None:
        node_type: NodeType = node.type
        inputs: dict[str, TextureValue | _Binding] = {}
        for socket in node_type.inputs:
            ref = node.inputs.get(socket.name)
            if ref is None or _absent(ref, gbuffer):
                inputs[socket.name] = _Binding("constant")  # unconnected, or an optional role the input lacks
            elif ref.node == SOURCE and ref.socket in DERIVED:
                inputs[socket.name] = _Binding("derived", ref.socket)
            else:
                inputs[socket.name] = gbuffer.roles[ref.socket] if ref.node == SOURCE else values[ref]
        passes = node_type.passes()
        internal = []
        for index, stage in enumerate(passes):
            final = index == len(passes) - 1
            key = None
            # Cacheable: reads no parameter and only the G-buffer (a pooled texture may hold
            # another setting's result next time under the same id).
            from_gbuffer = all(node.inputs.get(n) is None or node.inputs[n].node == SOURCE for n in stage.reads)
            if not final and stage.params == () and from_gbuffer and self._stage_cache is not None:
                key = (node.name, stage.function, tuple(
                    (n, id(v.texture), v.swizzle) if isinstance(v, TextureValue) else (n, v.kind, v.swizzle)
                    for n, v in ((n, inputs[n]) for n in stage.reads)))
                if key in self._stage_cache:
                    for socket, value in zip(stage.outputs, self._stage_cache[key]):
                        inputs[socket.name] = value
                    continue
            outputs = []
            for socket in stage.outputs:
                texture = self.pool.acquire(gbuffer.size, TEXTURE_COMPONENTS[socket.format])
                value = TextureValue(texture, _SWIZZLE[socket.format])
                if final:
                    pooled.add(id(texture))
                    values[Ref(node.name, socket.name)] = value
                else:
                    inputs[socket.name] = value
                    if key is None:
                        internal.append(texture)
                outputs.append(texture)
            self._draw(node, stage, {name: inputs[name] for name in stage.reads}, outputs, gbuffer.frame)
            if key is not None:
                self._stage_cache[key] = [inputs[socket.name] for socket in stage.outputs]
        for texture in internal:
            self.pool.release(texture)

    @contextmanager
    def reusing_parameter_free_passes(self):
        """Within the block, a pass that reads no parameter (sobel_edges' gradients) runs once
        per set of input textures and is reused by later runs: for sweeps over one G-buffer.
        The G-buffer must not change inside the block."""
        self._stage_cache = {}
        try:
            yield
        finally:
            for values in self._stage_cache.values():
                for value in values:
                    self.pool.release(value.texture)
            self._stage_cache = None

    def _draw(self, node, stage: Stage, inputs: dict, outputs: list, frame: Frame) -> None:
        node_type = node.type
        units: dict[int, tuple[int, object]] = {}  # texture id → (unit, texture)
        bindings = {}
        for name, value in inputs.items():
            if isinstance(value, _Binding):
                bindings[name] = value
                continue
            unit, _ = units.setdefault(id(value.texture), (len(units), value.texture))
            bindings[name] = _Binding("texture", value.swizzle, f"tex_{unit}")
        program, vao = _program(self.ctx, generate_source(node_type, stage, bindings))
        self._framebuffer(outputs).use()
        self.ctx.disable(self.ctx.DEPTH_TEST | self.ctx.BLEND | self.ctx.CULL_FACE)
        _set_frame_uniforms(program, frame)
        for param in node_type.params:
            name = f"p_{param.name}"
            if name in program:
                value = node.params[param.name]
                program[name].value = int(value) if param.kind in ("int", "bool") else value
        for unit, texture in units.values():
            if f"tex_{unit}" in program:
                program[f"tex_{unit}"].value = unit
                texture.use(location=unit)
        vao.render(vertices=3)

    def _framebuffer(self, textures: list):
        """A framebuffer per set of pooled output textures, kept as long as they are."""
        key = tuple(t.glo for t in textures)
        if key not in self._framebuffers:
            self._framebuffers[key] = self.ctx.framebuffer(color_attachments=textures)
        return self._framebuffers[key]

    def close(self) -> None:
        """Release the pool's textures and their framebuffers."""
        bind_idle_framebuffer(self.ctx)
        for framebuffer in self._framebuffers.values():
            framebuffer.release()
        self._framebuffers.clear()
        self.release_outputs()
        self.pool.clear()


def _absent(ref: Ref, gbuffer: GpuGBuffer) -> bool:
    """A G-buffer role the input does not have (derived ones are always there)."""
    return ref.node == SOURCE and ref.socket not in gbuffer.roles and ref.socket not in DERIVED


def _set_frame_uniforms(program, frame: Frame) -> None:
    for name, value in (("u_light", frame.light), ("u_ndc_to_ray", frame.ndc_to_ray),
                        ("u_size", (float(frame.width), float(frame.height)))):
        if name in program:
            program[name].value = value


def read_value(value: TextureValue, fmt: str) -> np.ndarray:
    """Read one socket's texture back: (H, W) for float, (H, W, C) otherwise; top row first."""
    texture = value.texture
    width, height = texture.size
    buffer = np.empty((height, width, texture.components), dtype=np.float32)
    texture.read_into(buffer)
    return select_components(buffer, value.swizzle[:FORMATS[fmt]])


