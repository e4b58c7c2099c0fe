"""Grouping a plan's node passes into GPU passes: automatic fusion of per-pixel chains.

A node pass that reads an input at neighbouring pixels (a `sampled` socket: Sobel's taps,
a widening footprint) needs its inputs in textures, so it starts a new GPU pass. A node
with one pass that reads every input only at the pixel it writes joins the GPU pass
before it: its inputs are G-buffer roles, textures written earlier, or values computed in
the same shader a few lines up, which never leave the registers. Plain Python: the
executor turns each `GpuPass` into one generated shader.

    comic: [edges.gradient (+ edges.core, for wide lines)] [edges.widen_x] [edges.final + toon + composite]
    ink:   … [edges.final] [clean.keep (host)] [clean + …]

A value is written to a texture only when a later GPU pass reads it or it is a pipeline
output; everything else stays local to its shader. A host pass (`Stage.host`: clean_strokes'
labelling) is a pass of its own that nothing joins.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from npr_post.graph.node_types import Socket, Stage
from npr_post.graph.pipeline import SOURCE, NodeSpec, Plan

MAX_WRITES = 8  # colour attachments every GL 4.5 implementation offers
# Node passes fused into one shader at most: a chain of 900 per-pixel nodes made one shader
# that llvmpipe's LLVM compiled for minutes in 24 GB (deaf to SIGTERM inside the draw call);
# cut into passes of 16, it compiles one program that every full pass reuses. No bundled
# pipeline fuses more than 4.
MAX_FUSED_STEPS = 16


@dataclass(frozen=True)
class NodeStep:
    """One pass of one node inside a GPU pass."""

    node: NodeSpec
    stage: Stage
    final: bool  # the node's last pass: its outputs are the node's outputs

    def key(self, socket: str) -> str:
        """The value key of one of this step's outputs: `node.socket` for a node output,
        `node/socket` for an internal result read by the node's next pass."""
        return f"{self.node.name}.{socket}" if self.final else f"{self.node.name}/{socket}"

    def read_key(self, name: str) -> str:
        """The value key an input name of this step reads: a node input's reference
        (`node.socket` or `gbuffer.role`), or an earlier pass's internal result."""
        ref = self.node.inputs.get(name)
        if ref is not None:
            return str(ref)
        if self.node.type.input(name) is not None:
            return ""  # an unconnected optional input
        return f"{self.node.name}/{name}"

    @property
    def label(self) -> str:
        return self.node.name if self.final and len(self.node.type.passes()) == 1 else \
            f"{self.node.name}.{self.stage.function}"


@dataclass
class GpuPass:
    steps: list[NodeStep]
    writes: list[tuple[str, Socket]] = field(default_factory=list)  # (value key, socket) in location order
    # (output name, value key, socket): colour outputs written as 8-bit sRGB by this pass's
    # shader, after `writes` (see plan_passes' `encoded`)
    encodes: list[tuple[str, str, Socket]] = field(default_factory=list)
    release: list[str] = field(default_factory=list)  # value keys free after this pass

    @property
    def label(self) -> str:
        return " + ".join(step.label for step in self.steps)

    @property
    def host(self) -> bool:
        """A pass run on the host (Stage.host): one step, no shader."""
        return self.steps[0].stage.host is not None


def reads_neighbours(step: NodeStep) -> bool:
    return any(step.stage.samples(step.node.type, name) for name in step.stage.reads)


def plan_passes(plan: Plan, fuse: bool = True, encoded: set[str] = frozenset(), sweep: bool = False,
                height: int | None = None) -> list[GpuPass]:
    """The plan's node passes grouped into GPU passes (one pass per node pass when not `fuse`).

    encoded: names of colour outputs wanted as 8-bit sRGB (what a PNG stores): the shader
    that computes one writes it so, and its float value is written only if something else
    needs it.
    sweep: for runs that keep the passes reading no parameter (Executor.reusing_…): nothing
    joins such a pass, so that it stays one that can be kept (sobel_edges' gradient, without
    its core, which reads the thresholds), and a pass its readers can do without
    (`Stage.left_out`) is left to them (sobel_edges' core: the x widening thresholds its taps
    itself).
    height: the image's (its textures'), for Stage.left_out; None keeps such passes unless
    sweeping (a plan printed before the image is known)."""
    passes: list[GpuPass] = []
    for plan_step in (_sink_role_readers(plan.steps) if fuse else plan.steps):
        node = plan_step.node
        stages = node.type.passes()
        for index, stage in enumerate(stages):
            if fuse and stage.left_out is not None and (
                    sweep or (height is not None and stage.left_out(node.params, height))):
                continue
            step = NodeStep(node, stage, index == len(stages) - 1)
            current = passes[-1] if passes else None
            # A one-pass node joins whatever pass is before it; a node's later pass joins only its
            # own previous pass (a pass of another node may sit between: toon moved to its reader).
            joins = (fuse and current is not None and not reads_neighbours(step)
                     and stage.host is None and not current.host and len(current.steps) < MAX_FUSED_STEPS
                     and (len(stages) == 1 or (index > 0 and current.steps[-1].node is node))
                     and not (sweep and all(s.stage.params == () and not s.final for s in current.steps)))
            if joins:
                current.steps.append(step)
            else:
                passes.append(GpuPass([step]))
    encoded = {name for name in encoded if plan.outputs[name].node != SOURCE}
    floats = {str(ref) for name, ref in plan.outputs.items() if name not in encoded}
    _lifetimes(passes, floats)
    for name in sorted(encoded):
        key = str(plan.outputs[name])
        for gpu_pass in passes:
            for step in gpu_pass.steps:
                socket = next((s for s in step.stage.outputs if step.key(s.name) == key), None)
                if socket is not None:
                    gpu_pass.encodes.append((name, key, socket))
    if fuse and any(len(p.writes) + len(p.encodes) > MAX_WRITES for p in passes):
        return plan_passes(plan, False, encoded, sweep, height)  # too many values leave one shader: do not fuse
    return passes


def _sink_role_readers(steps: list) -> list:
    """The plan's steps with each one-pass per-pixel node that reads only G-buffer roles (toon)
    moved to just before its first reader: it then joins its reader's GPU pass, and its output
    stays in registers instead of a texture written in one pass and read in the next (comic
    with clean_strokes: toon joins the composite after the host pass). Reading only roles, it
    needs nothing an earlier step makes, so the order stays valid."""
    ordered = list(steps)
    for step in steps:
        node = step.node
        stages = node.type.passes()
        movable = (len(stages) == 1 and stages[0].host is None and not reads_neighbours(NodeStep(node, stages[0], True))
                   and all(ref.node == SOURCE for ref in node.inputs.values()))
        if not movable:
            continue
        readers = [i for i, other in enumerate(ordered) if any(ref.node == node.name for ref in other.node.inputs.values())]
        if readers:  # (a node read by none, an output alone, stays where it is)
            ordered.remove(step)
            ordered.insert(readers[0] - 1, step)
    return ordered


def _lifetimes(passes: list[GpuPass], outputs: set[str]) -> None:
    """Which values each pass writes, and after which pass each texture is free."""
    last_read: dict[str, int] = {}
    for index, gpu_pass in enumerate(passes):
        for step in gpu_pass.steps:
            for name in step.stage.reads:
                last_read[step.read_key(name)] = index
    for index, gpu_pass in enumerate(passes):
        for step in gpu_pass.steps:
            for socket in step.stage.outputs:
                key = step.key(socket.name)
                if key in outputs or last_read.get(key, -1) > index:
                    gpu_pass.writes.append((key, socket))
    written = {key for gpu_pass in passes for key, _ in gpu_pass.writes}
    for key, index in last_read.items():
        if key in written and key not in outputs and not key.startswith(f"{SOURCE}."):
            passes[index].release.append(key)
