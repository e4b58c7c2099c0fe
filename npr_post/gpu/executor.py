"""Runs a pipeline `Plan` on the GPU: one generic executor for every per-pixel node.

For each node it generates a fragment shader around the node's GLSL function —
fetch each input (texture + swizzle, a derived value, or a neutral constant),
call `void <type>(inputs…, params…, out outputs…)`, write each output to its own
render target — compiles it once per device, and binds textures and uniforms by
the declared names. Uniforms and locals carry a per-node prefix (`n0_levels`), so
several nodes can share one generated shader. Intermediate textures come from the
device's pool and go back after their last consumer; the outputs stay checked out
until the caller releases them. Nothing is read back between nodes.
"""

from __future__ import annotations

import logging
from contextlib import contextmanager
from dataclasses import dataclass

from npr_post.core.errors import InputError
from npr_post.core.gbuffer import Frame
from npr_post.core.resources import expand_includes, shader_source
from npr_post.graph.node_types import PARAM_KINDS, NodeType, Stage
from npr_post.graph.pipeline import SOURCE, Plan, Ref
from npr_post.gpu.context import restore_state
from npr_post.gpu.textures import GpuGBuffer, TextureValue

log = logging.getLogger("npr_post")

# Texture components that hold each socket format (vec3 rides in RGBA).
TEXTURE_COMPONENTS = {"float": 1, "vec2": 2, "vec3": 4, "vec4": 4}
_SWIZZLE = {"float": "x", "vec2": "xy", "vec3": "xyz", "vec4": "xyzw"}
_PAD = {"float": "vec4({}, 0.0, 0.0, 1.0)", "vec2": "vec4({}, 0.0, 1.0)", "vec3": "vec4({}, 1.0)", "vec4": "{}"}
# G-buffer sockets computed in the shader instead of read from a texture.
DERIVED = {"view": "npr_view_vector(uv)"}


@dataclass
class _Binding:
    """How the generated shader gets one input: a texture, a derived value or a constant."""

    kind: str  # "texture", "derived" or "constant"
    swizzle: str = ""  # components, for a texture; the DERIVED name, for a derived value
    sampler: str = ""  # the sampler uniform; sockets reading one texture share it


def generate_source(node_type: NodeType, stage: Stage, bindings: dict[str, _Binding], prefix: str = "n0_") -> str:
    """The fragment shader that runs one pass of `node_type` once per pixel.

    Every uniform and local the node brings is named `<prefix><name>`: `n0_p_levels`,
    `n0_i_ndotl`, so that nodes with the same parameter names can share a shader."""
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
            body.append(f"    {glsl} {prefix}i_{name} = {fetch};")
    # Every pass's function is in the node's one GLSL file: the sampled sockets other
    # passes read get helpers here too, reading 0, so that the file compiles.
    others = [*node_type.inputs, *(o for st in node_type.stages[:-1] for o in st.outputs)]
    for socket in others:
        if socket.sampled and socket.name not in stage.reads:
            glsl = socket.format
            head.append(f"{glsl} {socket.name}_at(ivec2 offset) {{ return {glsl}(0.0); }}")
    for param in node_type.params:
        head.append(f"uniform {PARAM_KINDS[param.kind]} {prefix}p_{param.name};")
    for name, value in node_type.defines.items():
        head.append(f"#define {name} {value}")
    head.append(f'#include "{node_type.shader_file}"')
    stage_params = stage.param_names(node_type)
    for location, socket in enumerate(stage.outputs):
        head.append(f"layout(location = {location}) out vec4 out_{socket.name};")
        body.append(f"    {socket.format} {prefix}o_{socket.name};")
    args = [f"{prefix}i_{n}" for n in stage.reads if not node_type.socket(n).sampled]
    args += [f"{prefix}p_{name}" for name in stage_params] + [f"{prefix}o_{s.name}" for s in stage.outputs]
    body.append(f"    {stage.function}({', '.join(args)});")
    for socket in stage.outputs:
        body.append(f"    out_{socket.name} = {_PAD[socket.format].format(prefix + 'o_' + socket.name)};")
    return expand_includes("\n".join(head + ["", "void main() {"] + body + ["}"]))


class Outputs(dict):
    """A run's outputs by name (TextureValue each). They hold pooled textures until
    `release()`, or the end of a `with` block, hands them back."""

    def __init__(self, values: dict, pool, pooled: list):
        super().__init__(values)
        self._pool = pool
        self._pooled = pooled

    def release(self) -> None:
        for texture in self._pooled:
            self._pool.release(texture)
        self._pooled = []

    def __enter__(self) -> "Outputs":
        return self

    def __exit__(self, *exc) -> None:
        self.release()


class Executor:
    """Runs plans on one device; its pool and programs outlive the runs."""

    def __init__(self, device):
        self.device = device
        self.ctx = device.ctx
        self.pool = device.pool
        self._stage_cache: dict | None = None  # see reusing_parameter_free_passes

    def run(self, plan: Plan, gbuffer: GpuGBuffer) -> Outputs:
        """Execute every step. The outputs' textures stay checked out of the pool until
        the returned `Outputs` is released; on an exception nothing stays checked out."""
        self._check_roles(plan, gbuffer)
        values: dict[Ref, TextureValue] = {}
        pooled: dict[int, object] = {}  # id → texture checked out for a node's final outputs
        try:
            for step in plan.steps:
                self._run_node(step.node, gbuffer, values, pooled)
                for ref in step.release:
                    value = values.pop(ref, None)
                    if value is not None and id(value.texture) in pooled:
                        self.pool.release(pooled.pop(id(value.texture)))
            self.device.check_error("a pipeline pass")
            outputs = {name: values[ref] if ref.node != SOURCE else gbuffer.roles[ref.socket]
                       for name, ref in plan.outputs.items()}
        except BaseException:
            for texture in pooled.values():
                self.pool.release(texture)
            raise
        finally:
            restore_state(self.ctx)
        return Outputs(outputs, self.pool, list(pooled.values()))

    def _check_roles(self, plan: Plan, gbuffer: GpuGBuffer) -> None:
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

    def _run_node(self, node, gbuffer: GpuGBuffer, values: dict, pooled: dict) -> None:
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
        try:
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
                        pooled[id(texture)] = texture
                        values[Ref(node.name, socket.name)] = value
                    else:
                        inputs[socket.name] = value
                        internal.append(texture)
                    outputs.append(texture)
                self._draw(node, stage, {name: inputs[name] for name in stage.reads}, outputs, gbuffer.frame)
                if key is not None:  # drawn: the sweep's cache owns these textures from now on
                    self._stage_cache[key] = [inputs[socket.name] for socket in stage.outputs]
                    internal = [t for t in internal if t not in outputs]
        finally:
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
        source = generate_source(node_type, stage, bindings)
        program, vao = self.device.program(source, lambda: self._compile(source))
        self.device.framebuffer(outputs).use()
        self.ctx.enable_only(0)
        _set_frame_uniforms(program, frame)
        for param in node_type.params:
            name = f"n0_p_{param.name}"
            if name in program:
                value = node.params[param.name]
                program[name].value = int(value) if param.kind in ("int", "bool") else value
        for unit, texture in units.values():
            if f"tex_{unit}" in program:
                program[f"tex_{unit}"].value = unit
                texture.use(location=unit)
        vao.render(vertices=3)

    def _compile(self, source: str):
        program = self.ctx.program(vertex_shader=shader_source("fullscreen.vert"), fragment_shader=source)
        if "clip_depth" in program:
            program["clip_depth"].value = 0.0
        return program


def _absent(ref: Ref, gbuffer: GpuGBuffer) -> bool:
    """A G-buffer role the input does not have (derived ones are always there)."""
    return ref.node == SOURCE and ref.socket not in gbuffer.roles and ref.socket not in DERIVED


def _set_frame_uniforms(program, frame: Frame) -> None:
    for name, value in (("u_light", frame.light), ("u_ndc_to_ray", frame.ndc_to_ray),
                        ("u_size", (float(frame.width), float(frame.height)))):
        if name in program:
            program[name].value = value
