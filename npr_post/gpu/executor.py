"""Runs a pipeline `Plan` on the GPU: one generic executor for every per-pixel node.

The plan's node passes are grouped into GPU passes (`npr_post.graph.fusion`): a pass
that reads neighbours starts a new one, and the per-pixel nodes after it join it. For
each GPU pass the executor generates one fragment shader around the nodes' GLSL
functions — fetch each input (a texture, a derived value, a neutral constant, or a value
an earlier node of the same shader computed), call `void <type>(inputs…, params…, out
outputs…)` node after node, write the values later passes or the caller need — compiles
it once per device, and binds textures and uniforms by the declared names. Uniforms and
locals carry a per-node prefix (`n0_p_levels`, `n1_o_color`). Intermediate textures come
from the device's pool and go back after their last reader; the outputs stay checked out
until the caller releases them. Nothing is read back between nodes. A pass whose inputs have
a bbox (npr_post.core.bbox) draws only inside theirs grown by its reach, its results are read
clamped to it, and the outputs get the texels outside it copied from its edge (`_filled`).
"""

from __future__ import annotations

import logging
import re
import time
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

from npr_post.core.bbox import MARGIN, BBox, downscaled, edge_texels, grow, union
from npr_post.core.errors import InputError
from npr_post.core.gbuffer import ROLES_OFTEN_ABSENT, Frame
from npr_post.core.resources import expand_includes, shader_source
from npr_post.graph.fusion import GpuPass, NodeStep, plan_passes
from npr_post.graph.node_types import PARAM_KINDS, RAMP_STOPS, ramp_uniform
from npr_post.graph.pipeline import SOURCE, Plan, Ref
from npr_post.gpu.context import restore_state
from npr_post.gpu.fill import fill_all, fill_outside
from npr_post.gpu.pool import RGBA8
from npr_post.gpu.textures import GpuGBuffer, TextureValue, read_value

log = logging.getLogger("npr_post")

# Texture components that hold each socket format (vec3 rides in RGBA).
TEXTURE_COMPONENTS = {"float": 1, "vec2": 2, "vec3": 4, "vec4": 4}
_SWIZZLE = {"float": "x", "vec2": "xy", "vec3": "xyz", "vec4": "xyzw"}
_PAD = {"float": "vec4({}, 0.0, 0.0, 1.0)", "vec2": "vec4({}, 0.0, 1.0)", "vec3": "vec4({}, 1.0)", "vec4": "{}"}
# The N for which the last pass resolves its samples in its shader (resolving_passes). Hand-timed
# with the per-pass timings, comic on spot at 1080p, its last pass + the separate resolve against
# the in-shader mean: N = 2 122 → 111 ms, N = 4 678 → 629; N = 3 first 355 → 400, then, once the
# G-buffer and area passes drew less, whole frames 436–442 → 411–415 ms (interleaved). The
# unmeasured N > 4 keep the separate resolve.
IN_SHADER_RESOLVE = (2, 3, 4)
# What marks a node's GLSL as looking at the pixel's position, or taking derivatives (both
# change its bbox, see Executor._step_boxes).
_POSITION = re.compile(r"\b(gl_FragCoord|gl_SamplePosition|uv|npr_view_vector)\b")
_DERIVATIVES = re.compile(r"\b(dFdx|dFdy|fwidth)\w*\b")
_SHADER_USES: dict[tuple, bool] = {}


def _shader_uses(node_type, pattern: re.Pattern) -> bool:
    key = (node_type.shader_file, pattern.pattern)
    if key not in _SHADER_USES:
        _SHADER_USES[key] = bool(pattern.search(shader_source(node_type.shader_file)))
    return _SHADER_USES[key]


def reads_position(node_type) -> bool:
    """Whether the node's GLSL looks at the pixel's position (gl_FragCoord, `uv`, the view
    vector): its result over a background then changes from pixel to pixel, so no bbox holds
    it (core.bbox). Read from the shader file, so a new node is never wrongly bounded."""
    return _shader_uses(node_type, _POSITION)


def takes_derivatives(node_type) -> bool:
    """Whether the node's GLSL takes screen-space derivatives (dFdx, dFdy, fwidth): they read
    the other pixels of a 2×2 quad, a reach of 1 whatever the node declares."""
    return _shader_uses(node_type, _DERIVATIVES)


# G-buffer sockets computed in the shader instead of read from a texture.
DERIVED = {"view": "npr_view_vector(uv)"}


@dataclass
class _Binding:
    """How the generated shader gets one input."""

    kind: str  # "texture", "derived", "constant" or "local"
    swizzle: str = ""  # components, for a texture; the DERIVED name, for a derived value
    sampler: str = ""  # the sampler uniform (sockets reading one texture share it); the local, for "local"
    # A texture's bbox (core.bbox): outside it all is its edge's value (an earlier pass's
    # result, a rendered or uploaded role, whose texels there are stale: reads are `clamped` to
    # it), or background (a role whole, with the G-buffer's box). None: unknown.
    bbox: BBox | None = None
    clamped: bool = False
    # 0 wherever the G-buffer's coverage is 0 outside its bbox: the coverage itself, or a
    # texture that is (TextureValue.zero_outside)
    zero_outside: bool = False


def generate_source(gpu_pass: GpuPass, bindings: list[dict[str, _Binding]], height: int = 0,
                    objects: int = 2, resolve: int = 1) -> str:
    """The fragment shader that runs one GPU pass once per pixel: each step's function in
    turn, with `bindings[k]` saying how step k gets each of its reads. `height` is the
    image's and `objects` the G-buffer's object count (1, or 2 for more), for nodes that
    specialise their shader on them (NodeType.specialize).

    resolve N > 1: each fragment is an output pixel of an N×-supersampled image; the steps run
    at its N×N samples (`uv` set to each sample's centre in turn, the inputs at the N× size)
    and the pass writes their mean, as resolve.frag's box would, encoding after the mean."""
    head = ["#version 450 core", "in vec2 uv;" if resolve == 1 else "vec2 uv;  // the sample's (set below)"]
    if resolve > 1:
        head.append(f"#define NPR_DERIVATIVE_SCALE {1.0 / resolve!r}")
    head.append('#include "common.glsl"')
    body: list[str] = []
    included: list = []
    for k, (step, binds) in enumerate(zip(gpu_pass.steps, bindings)):
        node_type, stage, prefix = step.node.type, step.stage, f"n{k}_"
        for name in stage.reads:
            socket = node_type.socket(name)
            glsl, binding = socket.format, binds[name]
            if binding.kind == "texture":
                # One sampler per texture: reads of the same texel by two sockets (depth and
                # normal share a target) become one fetch the compiler can merge.
                if f"uniform sampler2D {binding.sampler};" not in head:
                    head.append(f"uniform sampler2D {binding.sampler};")
                at_pixel, at_offset, at_corner = "uv", "uv + vec2(offset) / u_size", "uv + corner / u_size"
                if binding.clamped:
                    # Reads clamped to the texture's bbox, <sampler>_box = its first and last
                    # texel centres (uv): outside it the value is its edge's (core.bbox).
                    box = f"{binding.sampler}_box"
                    if f"uniform vec4 {box};" not in head:
                        head.append(f"uniform vec4 {box};")
                    at_pixel, at_offset = (f"clamp({coord}, {box}.xy, {box}.zw)" for coord in (at_pixel, at_offset))
                    at_corner = f"clamp({at_corner}, {box}.xy + 0.5 / u_size, {box}.zw - 0.5 / u_size)"
                fetch = f"texture({binding.sampler}, {at_pixel}).{binding.swizzle}"
                sampled = f"texture({binding.sampler}, {at_offset}).{binding.swizzle}"
                # The 2×2 texels around the pixel's corner `corner` (±0.5, ±0.5 texels from its
                # centre), unfiltered: four such gathers read a 3×3 neighbourhood of one channel.
                gathered = (f"textureGather({binding.sampler}, {at_corner}, "
                            f"{'xyzw'.index(binding.swizzle[0])})")
            elif binding.kind == "derived":
                fetch = sampled = DERIVED[binding.swizzle]
                gathered = "vec4(0.0)"
            elif binding.kind == "local":
                fetch = sampled = binding.sampler
                gathered = "vec4(0.0)"
            elif socket.fallback:
                fetch = sampled = f"{prefix}p_{socket.fallback}"  # unconnected: the parameter
                gathered = "vec4(0.0)"
            else:
                fetch = sampled = f"{glsl}(0.0)"
                gathered = "vec4(0.0)"
            if stage.samples(node_type, name):  # only a pass's first step reads neighbours (fusion's rule)
                head.append(f"{glsl} {name}_at(ivec2 offset) {{ return {sampled}; }}")
                if glsl == "float":
                    head.append(f"vec4 {name}_gather(vec2 corner) {{ return {gathered}; }}")
            else:
                body.append(f"    {glsl} {prefix}i_{name} = {fetch};")
        if node_type not in included:
            included.append(node_type)
            # Every pass's function is in the node's one GLSL file: the sampled sockets other
            # passes read get helpers here too, reading 0, so that the file compiles.
            others = [*node_type.inputs, *(o for st in node_type.stages[:-1] for o in st.outputs)]
            for socket in others:
                real = k == 0 and socket.name in stage.reads and stage.samples(node_type, socket.name)
                if socket.sampled and not real:
                    head.append(f"{socket.format} {socket.name}_at(ivec2 offset) {{ return {socket.format}(0.0); }}")
                    if socket.format == "float":
                        head.append(f"vec4 {socket.name}_gather(vec2 corner) {{ return vec4(0.0); }}")
            defines = dict(node_type.defines)
            # NPR_CONNECTED_<INPUT>: whether an optional input the pass reads holds data (1) or
            # reads 0 because it is unconnected or the G-buffer lacks the role (0).
            for other_step, other_binds in zip(gpu_pass.steps, bindings):
                if other_step.node.type is not node_type:
                    continue
                for name in other_step.stage.reads:
                    socket = node_type.input(name)
                    held = int(other_binds[name].kind in ("texture", "derived", "local"))
                    if socket is not None and socket.optional:
                        key = f"NPR_CONNECTED_{name.upper()}"
                        defines[key] = max(defines.get(key, held), held)
                    elif socket is None and _made_by_a_pass_left_out(node_type, name):
                        key = f"NPR_COMPUTED_{name.upper()}"  # 0 when that pass was left out
                        defines[key] = max(defines.get(key, held), held)
            if node_type.specialize is not None:
                # The node's GLSL is included once for all its steps in the pass: each constant
                # takes the largest value any of them asks for (a loop bound that reaches
                # further, a feature any of them uses), which every step's result allows.
                asked = [s.node.params for s in gpu_pass.steps if s.node.type is node_type]
                for params in asked:
                    for name, value in node_type.specialize(params, height, objects).items():
                        defines[name] = max(defines.get(name, value), value)
            for name, value in defines.items():
                head.append(f"#define {name} {value}")
            head.append(f'#include "{node_type.shader_file}"')
        for param in node_type.params:
            array = f"[{RAMP_STOPS}]" if param.kind == "ramp" else ""
            head.append(f"uniform {PARAM_KINDS[param.kind]} {prefix}p_{param.name}{array};")
        for socket in stage.outputs:
            body.append(f"    {socket.format} {prefix}o_{socket.name};")
        args = [f"{prefix}i_{n}" for n in stage.reads if not stage.samples(node_type, n)]
        args += [f"{prefix}p_{name}" for name in stage.param_names(node_type)]
        args += [f"{prefix}o_{s.name}" for s in stage.outputs]
        body.append(f"    {stage.function}({', '.join(args)});")
    local = {step.key(s.name): f"n{k}_o_{s.name}" for k, step in enumerate(gpu_pass.steps) for s in step.stage.outputs}
    values = [_PAD[socket.format].format(local[key]) for key, socket in gpu_pass.writes]
    values += [local[key] for _, key, _ in gpu_pass.encodes]  # colour: premultiplied vec4
    encoded = [False] * len(gpu_pass.writes) + [True] * len(gpu_pass.encodes)
    for location in range(len(values)):
        head.append(f"layout(location = {location}) out vec4 out_{location};")
    if resolve == 1:
        main = body + [f"    out_{k} = {f'npr_encode_srgb8({v})' if e else v};"
                       for k, (v, e) in enumerate(zip(values, encoded))]
    else:
        # The mean of the N×N samples: premultiplied colour averages correctly (its alpha becomes
        # the pixel's covered share) and line coverage averages like it.
        main = [f"    vec4 npr_sum_{k} = vec4(0.0);" for k in range(len(values))]
        main += [f"    for (int npr_j = 0; npr_j < {resolve}; ++npr_j) {{",
                 f"    for (int npr_i = 0; npr_i < {resolve}; ++npr_i) {{",
                 f"    uv = (floor(gl_FragCoord.xy) * {float(resolve)!r} + vec2(npr_i, npr_j) + 0.5) / u_size;"]
        main += body + [f"    npr_sum_{k} += {v};" for k, v in enumerate(values)] + ["    }", "    }"]
        count = float(resolve * resolve)  # (divided, not multiplied by 1/N², as resolve.frag does)
        main += [f"    out_{k} = {f'npr_encode_srgb8(npr_sum_{k} / {count!r})' if e else f'npr_sum_{k} / {count!r}'};"
                 for k, e in enumerate(encoded)]
    return expand_includes("\n".join(head + ["", "void main() {"] + main + ["}"]))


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
    """Runs plans on one device; its pool and programs outlive the runs.

    fuse: group per-pixel chains into one shader (the default); False runs one GPU pass
    per node pass, for debugging and for the benchmark."""

    def __init__(self, device, fuse: bool = True):
        self.device = device
        self.ctx = device.ctx
        self.pool = device.pool
        self.fuse = fuse
        self._stage_cache: dict | None = None  # see reusing_parameter_free_passes
        self._unchanged = False  # see reusing_unchanged_passes
        self._slots: dict = {}  # reusing_unchanged_passes: a pass's slot → the key it holds now
        self._logged: set[tuple] = set()  # the pass lists --debug has printed

    def passes(self, plan: Plan, encoded=frozenset(), height: int | None = None) -> list[GpuPass]:
        """The GPU passes of `plan` for images `height` pixels high (see plan_passes)."""
        return plan_passes(plan, self.fuse, encoded, sweep=self._stage_cache is not None, height=height)

    def resolving_passes(self, plan: Plan, encoded, height: int, resolve: int) -> tuple[list[GpuPass], int | None]:
        """(passes, index of the pass that resolves N×N samples in its shader, or None) for a run
        on an N×-supersampled G-buffer (resolve = N > 1; fused only): the last pass, when every
        value it writes is an output (no later pass reads it) and it is no host pass, evaluates
        its steps at each output pixel's samples and writes their mean at the output size,
        encoding the colour outputs it makes after the mean. Its outputs then skip the
        separate resolve (and the N×-size colour write and read it costs); the others are
        left to it, unencoded. resolve = 1: (passes, None)."""
        if resolve == 1:
            return self.passes(plan, encoded, height), None
        if resolve not in IN_SHADER_RESOLVE:
            return self.passes(plan, frozenset(), height), None
        finals = {str(ref) for ref in plan.outputs.values()}
        last = (self.passes(plan, frozenset(), height) or [None])[-1]
        if not self.fuse or last is None or last.host or not all(key in finals for key, _ in last.writes):
            return self.passes(plan, frozenset(), height), None
        made = {key for key, _ in last.writes}
        passes = self.passes(plan, {name for name in encoded if str(plan.outputs[name]) in made}, height)
        return passes, len(passes) - 1

    def reserve(self, plan: Plan, size: tuple[int, int], encoded=frozenset(), held=(), resolve: int = 1) -> None:
        """Allocate now the pool textures a `run` of `plan` at `size` will check out, and give
        them back: the run then finds them free. `held`: pool keys (components) of textures the
        caller takes first and keeps through the run (an upload's planes).

        Allocating is first touch of fresh memory: llvmpipe clears a new texture, and a 1080p
        RGBA32F one took about 20 ms here, 90 ms for the seven of a comic frame, which a caller
        can overlap with other work (load_input: the EXR decode). The textures taken are those
        of the run, pass by pass (each pass's writes, freed after their last reader), so the
        pool ends up holding no more than the run would have made itself. resolve: as `run`'s."""
        taken, values = [], {}
        try:
            for key in held:  # (one by one: a failing allocation leaves the earlier ones in `taken`)
                taken.append(self.pool.acquire(size, key))
            passes, resolved = self.resolving_passes(plan, encoded, size[1], resolve)
            for index, gpu_pass in enumerate(passes):
                written = size if index != resolved else (size[0] // resolve, size[1] // resolve)
                for key, socket in gpu_pass.writes:
                    values[key] = self.pool.acquire(written, TEXTURE_COMPONENTS[socket.format])
                for name, _, _ in gpu_pass.encodes:
                    values[f"{name}#srgb8"] = self.pool.acquire(written, RGBA8)
                for key in gpu_pass.release:
                    if key in values:
                        self.pool.release(values.pop(key))
        finally:
            for texture in [*taken, *values.values()]:
                self.pool.release(texture)

    def run(self, plan: Plan, gbuffer: GpuGBuffer, timings: dict | None = None,
            encoded=frozenset(), resolve: int = 1) -> Outputs:
        """Execute every pass. The outputs' textures stay checked out of the pool until
        the returned `Outputs` is released; on an exception nothing stays checked out.

        timings: a dict that receives {pass label: ms} with ctx.finish() after every pass
        (for benchmarks: it stops llvmpipe overlapping the passes).
        encoded: colour output names to compute as 8-bit sRGB with straight alpha in the shader
        that makes them (an RGBA8 texture: what a PNG stores, read back at a quarter of the
        bytes).
        resolve: N > 1 for a G-buffer of N×N samples a pixel: the last pass may resolve them
        in its shader (`resolving_passes`); its outputs are then at the output size, and only
        those are encoded."""
        self._check_roles(plan, gbuffer)
        values: dict[str, TextureValue] = {}  # value key → texture holding it
        pooled: dict[int, object] = {}  # id → texture this run checked out and still holds
        origins: dict[str, object] = {}  # value key → what made it (reusing_unchanged_passes)
        finals = {str(ref) for ref in plan.outputs.values()}
        try:
            passes, resolved = self.resolving_passes(plan, encoded, gbuffer.frame.height, resolve)
            self._log_passes(passes, resolved, resolve)
            for index, gpu_pass in enumerate(passes):
                self._run_pass(gpu_pass, gbuffer, values, pooled, timings, origins, finals,
                               resolve if index == resolved else 1)
                for key in gpu_pass.release:
                    value = values.pop(key, None)
                    if value is not None and id(value.texture) in pooled:
                        self.pool.release(pooled.pop(id(value.texture)))
            self.device.check_error("a pipeline pass")
            # A role as an output: filled once, for this run and the next.
            gbuffer.complete([ref.socket for ref in plan.outputs.values() if ref.node == SOURCE])
            outputs = fill_all(self.device, {
                name: values.get(f"{name}#srgb8") or values[str(ref)] if ref.node != SOURCE
                else gbuffer.roles[ref.socket] for name, ref in plan.outputs.items()})
        except BaseException:
            for texture in pooled.values():
                self.pool.release(texture)
            raise
        finally:
            restore_state(self.ctx)
        kept = {id(v.texture) for v in outputs.values()}
        for texture_id in [t for t in pooled if t not in kept]:  # written but unread: free now
            self.pool.release(pooled.pop(texture_id))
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
            if role not in ROLES_OFTEN_ABSENT:
                log.warning("warning: the input has no %s: %s reads 0", role, where)

    def _cache_key(self, gpu_pass: GpuPass, gbuffer: GpuGBuffer, origins: dict, finals: set[str]):
        """A key when the pass may be reused within reusing_parameter_free_passes: one
        intermediate step that reads no parameter and only the G-buffer (a pooled texture
        may hold another setting's result next time under the same id). Within
        reusing_unchanged_passes, any pass that writes no output of the run: its key is its
        steps' parameters and what made each texture it reads."""
        if self._stage_cache is None:
            return None
        if self._unchanged:
            identity = self._identity(gpu_pass, gbuffer, origins)
            # What this pass writes is known by what made it, cached or not, so that the
            # passes reading it are reused only when it is unchanged too.
            origins.update({value_key: (identity, value_key) for value_key, _ in gpu_pass.writes})
            if gpu_pass.encodes or any(key in finals for key, _ in gpu_pass.writes):
                return None  # the caller owns the outputs' textures, so no cache may
            return identity
        if len(gpu_pass.steps) != 1:
            return None
        step = gpu_pass.steps[0]
        refs = [step.node.inputs.get(n) for n in step.stage.reads]
        if step.final or step.stage.params != () or any(r is not None and r.node != SOURCE for r in refs):
            return None
        roles = tuple((str(r), id(gbuffer.roles[r.socket].texture)) if r is not None and r.socket in gbuffer.roles
                      else str(r) for r in refs)
        return step.node.name, step.stage.function, roles

    @staticmethod
    def _identity(gpu_pass: GpuPass, gbuffer: GpuGBuffer, origins: dict) -> tuple:
        """(G-buffer, (node, function, parameters read) per step, what made each texture read)."""
        steps, reads = [], []
        for step in gpu_pass.steps:
            node = step.node
            steps.append((node.name, step.stage.function,
                          tuple((n, node.params[n]) for n in step.stage.param_names(node.type))))
            for name in step.stage.reads:
                ref = node.inputs.get(name)
                if ref is not None and ref.node == SOURCE:
                    role = gbuffer.roles.get(ref.socket)
                    reads.append((str(ref), None if role is None else id(role.texture)))
                elif step.read_key(name) in origins:
                    reads.append(origins[step.read_key(name)])
        return id(gbuffer), tuple(steps), tuple(reads)

    def _run_pass(self, gpu_pass: GpuPass, gbuffer: GpuGBuffer, values: dict, pooled: dict, timings,
                  origins: dict, finals: set[str], resolve: int = 1) -> None:
        key = self._cache_key(gpu_pass, gbuffer, origins, finals)
        if key is not None and key in self._stage_cache:
            values.update(self._stage_cache[key])
            return
        units: dict[int, tuple[int, object]] = {}  # texture id → (unit, texture)
        local: dict[str, str] = {}
        bindings = []
        for k, step in enumerate(gpu_pass.steps):
            binds = {}
            for name in step.stage.reads:
                binds[name] = self._binding(step, name, gbuffer, values, local, units)
            bindings.append(binds)
            local.update({step.key(s.name): f"n{k}_o_{s.name}" for s in step.stage.outputs})
        written = {}
        size = (gbuffer.size[0] // resolve, gbuffer.size[1] // resolve)  # (resolving: the output size)
        boxes, zeros = ({}, set()) if gpu_pass.host else self._step_boxes(gpu_pass, bindings, gbuffer)
        box = None if gpu_pass.host else self._pass_bbox(gpu_pass, boxes)
        if resolve > 1:
            box = None if box is None else downscaled(box, resolve, size)
            boxes = {key: None if b is None else downscaled(b, resolve, size) for key, b in boxes.items()}
        for value_key, socket in gpu_pass.writes:
            texture = self.pool.acquire(size, TEXTURE_COMPONENTS[socket.format])
            pooled[id(texture)] = texture
            written[value_key] = TextureValue(texture, _SWIZZLE[socket.format], boxes.get(value_key),
                                              value_key in zeros)
        for name, colour_key, _ in gpu_pass.encodes:
            texture = self.pool.acquire(size, RGBA8)
            pooled[id(texture)] = texture
            written[f"{name}#srgb8"] = TextureValue(texture, "xyzw", boxes.get(colour_key))
        values.update(written)
        start = time.perf_counter()
        if gpu_pass.host:
            self._run_host(gpu_pass.steps[0], gbuffer, values, written, self._filled)
        else:
            self._draw(gpu_pass, bindings, units, [v.texture for v in written.values()], gbuffer.frame,
                       gbuffer.objects, resolve, box)
        if timings is not None:
            self.ctx.finish()
            timings[gpu_pass.label] = (time.perf_counter() - start) * 1e3
        if key is not None:  # drawn: the sweep's cache owns these textures from now on
            for value in written.values():
                del pooled[id(value.texture)]
            self._stage_cache[key] = written
            if self._unchanged:  # one setting kept per pass and G-buffer: the one just drawn
                slot = key[0], tuple(step[:2] for step in key[1])
                previous = self._slots.get(slot)
                self._slots[slot] = key
                if previous is not None and previous != key:
                    for value in self._stage_cache.pop(previous).values():
                        self.pool.release(value.texture)

    @staticmethod
    def _pass_bbox(gpu_pass: GpuPass, boxes: dict) -> BBox | None:
        """The pass's bbox (core.bbox), where it draws: the union of the boxes of the values it
        writes (`boxes`, from `_step_boxes`); None (the whole image) where one of them has none."""
        written = [key for key, _ in gpu_pass.writes] + [key for _, key, _ in gpu_pass.encodes]
        if not written or any(boxes.get(key) is None for key in written):
            return None
        return union(boxes[key] for key in written)

    def _step_boxes(self, gpu_pass: GpuPass, bindings: list, gbuffer: GpuGBuffer) -> tuple[dict, set[str]]:
        """(Each step output's bbox by value key, the keys `_zero_outside` gives). A box: the
        union of the boxes of what the step reads (textures, and the earlier steps' values it
        takes from registers) grown by how far it
        reads them and MARGIN; None where a box is unknown, the step looks at the pixel's
        position (reads_position, or a derived input) but for where its output is 0
        (NodeType.zero_where), reads neighbours without a declared `Stage.reach`, or reads
        nothing that bounds it. (A step that reads only the G-buffer keeps its own box in a
        pass whose other steps have none: toon's colour after clean_strokes' mask.)"""
        boxes: dict[str, BBox | None] = {}
        zeros = self._zero_outside(gpu_pass, bindings)
        for step, binds in zip(gpu_pass.steps, bindings):
            keys = [step.key(socket.name) for socket in step.stage.outputs]
            position = reads_position(step.node.type) or any(b.kind == "derived" for b in binds.values())
            unbounded = position and not any(key in zeros for key in keys)
            boxes.update(dict.fromkeys(keys, None if unbounded else self._step_box(step, binds, boxes, gbuffer)))
        return boxes, zeros

    @staticmethod
    def _step_box(step: NodeStep, binds: dict, boxes: dict, gbuffer: GpuGBuffer) -> BBox | None:
        """One step's box for _step_boxes: its inputs' boxes (`boxes` holds the earlier steps')
        united and grown by its reach and MARGIN; None if an input has none or is read around
        without a declared reach."""
        node_type = step.node.type
        reach, inputs = (1 if takes_derivatives(node_type) else 0), []
        for name, binding in binds.items():
            if binding.kind == "texture":
                box = binding.bbox
            elif binding.kind == "local":
                box = boxes.get(step.read_key(name))
            else:
                continue  # a constant (or a derived value: the position test above) bounds nothing
            if box is None:
                return None
            inputs.append(box)
            if binding.kind == "texture" and step.stage.samples(node_type, name):
                if step.stage.reach is None:
                    return None
                reach = max(reach, int(step.stage.reach(step.node.params, gbuffer.frame.height)))
        return grow(union(inputs), reach + MARGIN, gbuffer.size) if inputs else None

    @staticmethod
    def _zero_outside(gpu_pass: GpuPass, bindings: list) -> set[str]:
        """The value keys of the pass's step outputs that are 0 wherever the G-buffer's
        coverage is 0 outside its bbox: a step's whose `NodeType.zero_where` input is the
        G-buffer's coverage or such a value (an earlier step's here, or a texture's)."""
        zeros: set[str] = set()
        for step, binds in zip(gpu_pass.steps, bindings):
            name = step.node.type.zero_where
            if name is None or name not in binds:
                continue
            binding = binds[name]
            if binding.zero_outside or (binding.kind == "local" and step.read_key(name) in zeros):
                zeros.update(step.key(socket.name) for socket in step.stage.outputs)
        return zeros

    def _filled(self, value: TextureValue) -> TextureValue:
        """`value` with every texel its own (gpu.fill.fill_outside)."""
        return fill_outside(self.device, value)

    @staticmethod
    def _run_host(step: NodeStep, gbuffer: GpuGBuffer, values: dict, written: dict, filled) -> None:
        """A host pass: its reads read back (None when unconnected or absent; an earlier pass's
        value `filled` first and the G-buffer completed, so that no stale texel outside a bbox
        is read), the stage's function on them, its outputs written into the pass's textures."""
        arrays = {}
        for name in step.stage.reads:
            ref, key = step.node.inputs.get(name), step.read_key(name)
            if not key or (ref is not None and _absent(ref, gbuffer)):
                arrays[name] = None
                continue
            if ref is not None and ref.node == SOURCE and ref.socket in DERIVED:
                raise InputError(f"{step.node.name}.{name}: a host pass cannot read the derived role {ref.socket}")
            if ref is not None and ref.node == SOURCE:  # (filled once, for this run and the next: tune's many)
                value = gbuffer.complete([ref.socket]).roles[ref.socket]
            else:
                value = filled(values[key])
            arrays[name] = read_value(value, step.node.type.socket(name).format)
        results = step.stage.host(arrays, step.node.params, gbuffer.frame)
        for socket in step.stage.outputs:
            value = written.get(step.key(socket.name))
            if value is None:
                continue  # read by nobody
            array = np.asarray(results[socket.name], dtype=np.float32)
            components = value.texture.components
            if array.ndim == 2:
                array = array[..., None]
            if array.shape[-1] < components:  # vec3 rides in RGBA
                array = np.concatenate([array, np.ones(array.shape[:2] + (components - array.shape[-1],),
                                                       np.float32)], axis=-1)
            value.texture.write(np.ascontiguousarray(array))

    def _binding(self, step: NodeStep, name: str, gbuffer, values: dict, local: dict, units: dict) -> _Binding:
        ref = step.node.inputs.get(name)
        if ref is not None and _absent(ref, gbuffer):
            return _Binding("constant")  # an optional role the input lacks
        if ref is not None and ref.node == SOURCE and ref.socket in DERIVED:
            return _Binding("derived", ref.socket)
        key = step.read_key(name)
        if not key:
            return _Binding("constant")  # unconnected
        if ref is None and key not in values and key not in local and self._left_out(step, name):
            return _Binding("constant")  # made by a pass left out (NPR_COMPUTED_<NAME> = 0)
        if key in local:
            return _Binding("local", sampler=local[key])
        role = ref is not None and ref.node == SOURCE
        value = gbuffer.roles[ref.socket] if role else values[key]
        unit, _ = units.setdefault(id(value.texture), (len(units), value.texture))
        if role:
            # A rendered role is stale outside its own box (GBufferPass.draw draws only inside
            # it): read clamped to it, as a pass's result.
            box = gbuffer.bbox if value.bbox is None else value.bbox
            return _Binding("texture", value.swizzle, f"tex_{unit}", bbox=box, clamped=value.bbox is not None,
                            zero_outside=ref.socket == "coverage")
        return _Binding("texture", value.swizzle, f"tex_{unit}", bbox=value.bbox, clamped=value.bbox is not None,
                        zero_outside=value.zero_outside)

    def _log_passes(self, passes: list[GpuPass], resolved: int | None, resolve: int) -> None:
        """With --debug, the GPU passes a run draws (once per distinct list: a sequence's frames
        repeat it): which there are depends on the G-buffer's height (Stage.left_out), its
        samples (the resolve in the last pass's shader), the outputs asked for and encoded."""
        if not log.isEnabledFor(logging.DEBUG):
            return
        lines = [f"pass {index + 1}: {gpu_pass.label}"
                 + (f" (resolving {resolve}x{resolve} samples)" if index == resolved else "")
                 for index, gpu_pass in enumerate(passes)]
        if tuple(lines) not in self._logged:
            self._logged.add(tuple(lines))
            for line in lines:
                log.debug("%s", line)

    def _left_out(self, step: NodeStep, name: str) -> bool:
        """Whether the earlier pass of step's node that makes `name` is one its readers can do
        without (Stage.left_out), so that its missing result means it was left out."""
        return self.fuse and _made_by_a_pass_left_out(step.node.type, name)

    @contextmanager
    def reusing_unchanged_passes(self):
        """Within the block, a pass that writes no output of its run and whose parameters and
        inputs are those of the last run is not drawn again: a parameter change re-runs only
        the passes downstream of it (serve). One result is kept per pass and G-buffer (the
        latest), so memory stays that of one run. The G-buffers must not change inside the
        block."""
        with self.reusing_parameter_free_passes():
            self._unchanged = True
            try:
                yield
            finally:
                self._unchanged = False
                self._slots = {}

    @contextmanager
    def reusing_parameter_free_passes(self):
        """Within the block, a pass that reads no parameter (sobel_edges' gradients) runs once
        per set of input textures and is reused by later runs: for sweeps over one G-buffer.
        The G-buffer must not change inside the block."""
        self._stage_cache = {}
        try:
            yield
        finally:
            for written in self._stage_cache.values():
                for value in written.values():
                    self.pool.release(value.texture)
            self._stage_cache = None

    def _draw(self, gpu_pass: GpuPass, bindings: list, units: dict, outputs: list, frame: Frame,
              objects: int, resolve: int = 1, box: BBox | None = None) -> None:
        source = generate_source(gpu_pass, bindings, frame.height, objects, resolve)
        program, vao = self.device.fullscreen_program(source, evictable=True)
        framebuffer = self.device.framebuffer(outputs)
        try:
            framebuffer.scissor = box  # (None: the whole image)
            framebuffer.use()
            self._set_uniforms(program, gpu_pass, bindings, units, frame)
            self.device.wait_before_draw()
            vao.render(vertices=3)
        finally:
            framebuffer.scissor = None  # (framebuffers are shared: the next user gets the whole image)

    def _set_uniforms(self, program, gpu_pass: GpuPass, bindings: list, units: dict, frame: Frame) -> None:
        """The pass's boxes, frame uniforms, parameters and textures, by name."""
        self.ctx.enable_only(0)
        for binds in bindings:
            for binding in binds.values():
                if binding.clamped and f"{binding.sampler}_box" in program:
                    x0, y0, x1, y1 = edge_texels(binding.bbox)  # their centres, in uv
                    program[f"{binding.sampler}_box"].value = (
                        (x0 + 0.5) / frame.width, (y0 + 0.5) / frame.height,
                        (x1 + 0.5) / frame.width, (y1 + 0.5) / frame.height)
        _set_frame_uniforms(program, frame)
        for k, step in enumerate(gpu_pass.steps):
            for param in step.node.type.params:
                name = f"n{k}_p_{param.name}"
                if name in program:
                    value = step.node.params[param.name]
                    if param.kind == "ramp":  # the compiler may keep fewer elements than declared
                        uniform = program[name]
                        stops = np.asarray(ramp_uniform(value), dtype="f4")[:max(1, uniform.array_length)]
                        uniform.write(stops.tobytes())
                    else:
                        program[name].value = int(value) if param.kind in ("int", "bool") else value
        for unit, texture in units.values():
            if f"tex_{unit}" in program:
                program[f"tex_{unit}"].value = unit
                texture.use(location=unit)


def _made_by_a_pass_left_out(node_type, name: str) -> bool:
    """Whether `name` is an output of one of node_type's passes that may be left out (Stage.left_out)."""
    return any(stage.left_out is not None and any(socket.name == name for socket in stage.outputs)
               for stage in node_type.passes())


def _absent(ref: Ref, gbuffer: GpuGBuffer) -> bool:
    """A G-buffer role the input does not have (derived ones are always there)."""
    return ref.node == SOURCE and ref.socket not in gbuffer.roles and ref.socket not in DERIVED


def _set_frame_uniforms(program, frame: Frame) -> None:
    for name, value in (("u_light", frame.light), ("u_object_light", frame.object_light),
                        ("u_ndc_to_ray", frame.ndc_to_ray),
                        ("u_size", (float(frame.width), float(frame.height)))):
        if name in program:
            program[name].value = value
