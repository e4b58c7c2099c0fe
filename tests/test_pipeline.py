"""Pipeline files: parsing, every error kind at once, ordering, culling, lifetimes. No GPU."""

from __future__ import annotations

import subprocess
import sys

import pytest

from npr_post.graph.pipeline import PipelineError, bundled_pipelines

from npr_post.nodes import REGISTRY, load_pipeline, parse_pipeline

CHAIN = """
[pipeline]
name = "chain"
outputs = { color = "c.color" }

[nodes.c]
type = "composite"
inputs = { base = "b.color", lines = "gbuffer.ndotl" }

[nodes.b]
type = "toon"
inputs = { ndotl = "gbuffer.ndotl" }

[nodes.unused]
type = "gooch"
inputs = { normal = "gbuffer.normal", ndotl = "gbuffer.ndotl", view = "gbuffer.view" }
"""


def issues_of(text, overrides=()):
    with pytest.raises(PipelineError) as caught:
        parse_pipeline(text, "test.toml", overrides)
    return caught.value.issues


def test_order_is_computed_and_unreached_nodes_are_culled():
    pipeline = parse_pipeline(CHAIN)
    assert pipeline.order == ["b", "c"]  # file order is c, b
    assert pipeline.culled == ["unused"]
    assert "unused" not in pipeline.nodes
    assert pipeline.nodes["b"].inputs["coverage"].socket == "coverage"  # the optional input's default
    assert pipeline.sources() == {"ndotl", "coverage"}


def test_every_problem_is_reported_at_once_with_suggestions():
    text = """
[pipeline]
name = "broken"
outputs = { color = "comp.colour" }
extra = 1

[nodes.comp]
type = "composite"
inputs = { base = "ton.color", lines = "gbuffer.normal", linez = "gbuffer.ndotl" }
params = { line_colour = [0, 0, 0] }

[nodes.ton]
type = "tooon"

[nodes.t2]
type = "toon"
params = { levels = 0, base_color = [2, 0, 0], ambient = "lots" }

[nodes.g]
type = "gooch"
inputs = { normal = "gbuffer.normals", ndotl = "gbuffer.ndotl", view = "gbuffer.view" }
"""
    issues = issues_of(text)
    kinds = [issue.kind for issue in issues]
    text_of = "\n".join(str(i) for i in issues)
    assert kinds.count("unknown-key") == 1 and "extra" in text_of
    assert "unknown-type" in kinds and "did you mean 'toon'" in text_of
    assert "unknown-socket" in kinds and "did you mean 'lines'" in text_of  # linez
    assert "did you mean 'color'" in text_of  # comp.colour
    assert "did you mean 'normal'" in text_of  # gbuffer.normals
    assert "unknown-param" in kinds and "did you mean 'line_color'" in text_of
    assert "format-mismatch" in kinds and "takes float, but 'gbuffer.normal' is vec3" in text_of
    assert kinds.count("out-of-range") == 2  # levels 0, base_color [2, 0, 0]
    assert "bad-value" in kinds and "lots" in text_of
    assert "missing-input" in kinds and "ndotl" in text_of  # t2 has no inputs
    assert [i.node for i in issues if i.kind == "format-mismatch"] == ["comp"]


def test_cycles_print_their_path():
    # composite takes and gives premultiplied colour, so two can feed each other.
    text = """
[pipeline]
outputs = { color = "a.color" }
[nodes.a]
type = "composite"
inputs = { base = "b.color" }
[nodes.b]
type = "composite"
inputs = { base = "a.color" }
"""
    issues = issues_of(text)
    cycles = [i for i in issues if i.kind == "cycle"]
    assert len(issues) == len(cycles) == 1
    assert "a -> b -> a" in cycles[0].message


def test_duplicate_outputs_and_keys():
    text = CHAIN.replace('outputs = { color = "c.color" }', 'outputs = { color = "c.color", again = "c.color" }')
    assert [i.kind for i in issues_of(text)] == ["duplicate-output"]
    duplicated_key = CHAIN.replace('type = "toon"', 'type = "toon"\ntype = "gooch"')
    assert [i.kind for i in issues_of(duplicated_key)] == ["duplicate"]


def test_unknown_tables_node_references_and_reserved_names():
    text = CHAIN + '\n[nodez]\n[nodes.gbuffer]\ntype = "toon"\ninputs = { ndotl = "gbuffer.ndotl" }\n'
    text = text.replace('base = "b.color"', 'base = "bb.color"')
    issues = issues_of(text)
    kinds = {i.kind for i in issues}
    assert {"unknown-table", "reserved-name", "unknown-node"} <= kinds
    assert any("did you mean 'nodes'" in str(i) for i in issues)
    assert any("did you mean 'b'" in str(i) for i in issues)


def test_set_overrides_take_toml_values_and_are_validated():
    pipeline = parse_pipeline(CHAIN, overrides=["b.levels=3", "b.base_color=[0.8,0.5,0.3]", "c.background_alpha=1"])
    assert pipeline.nodes["b"].params["levels"] == 3
    assert pipeline.nodes["b"].params["base_color"] == (0.8, 0.5, 0.3)
    issues = issues_of(CHAIN, overrides=["b.levls=3", "bb.levels=3", "b.levels=99", "b.levels=many", "nonsense"])
    assert [i.kind for i in issues] == ["unknown-param", "unknown-node", "out-of-range", "bad-value",
                                        "bad-override"]


def test_parameter_values_are_held_to_their_declared_type_and_range():
    """At the ends of a declared range (toon.ambient in [0, 1]) and just past them; a boolean
    is no number (TOML keeps them apart, Python's bool is an int); a colour is three numbers."""
    assert parse_pipeline(CHAIN, overrides=["b.ambient=1.0"]).nodes["b"].params["ambient"] == 1.0
    assert parse_pipeline(CHAIN, overrides=["b.ambient=0"]).nodes["b"].params["ambient"] == 0.0
    for override, kind, fragment in [("b.ambient=1.01", "out-of-range", "out of range [0, 1]"),
                                     ("b.ambient=-0.01", "out-of-range", "out of range [0, 1]"),
                                     ("b.ambient=nan", "out-of-range", "nan"),
                                     ("b.levels=true", "bad-value", "expected a whole number"),
                                     ("b.levels=2.5", "bad-value", "expected a whole number"),
                                     ("b.ambient=true", "bad-value", "expected a number"),
                                     ("b.base_color=[1, 0, 0, 1]", "bad-value", "expected a colour"),
                                     ("b.base_color=[1, 0]", "bad-value", "expected a colour"),
                                     ("b.base_color=[1, true, 0]", "bad-value", "expected a colour")]:
        issues = issues_of(CHAIN, overrides=[override])
        assert [i.kind for i in issues] == [kind], override
        assert fragment in str(issues[0]), (override, str(issues[0]))


def test_culled_nodes_are_checked_for_cycles_too():
    """Two composites feeding each other that no output reaches: still a cycle, reported."""
    text = CHAIN + ('[nodes.x]\ntype = "composite"\ninputs = { base = "y.color" }\n'
                    '[nodes.y]\ntype = "composite"\ninputs = { base = "x.color" }\n')
    cycles = [i for i in issues_of(text) if i.kind == "cycle"]
    assert len(cycles) == 1
    assert "x -> y -> x" in cycles[0].message or "y -> x -> y" in cycles[0].message


def test_the_pipeline_hash_sees_every_output_and_parameter_but_not_the_name():
    """What a batch record compares (graph.writer.pipeline_hash): two outputs swapped between
    sockets, or a parameter, change it; the name and the doc do not, nor a parameter set to
    its default, nor the order the outputs or the nodes are listed in."""
    from npr_post.graph.writer import pipeline_hash

    two = CHAIN.replace('outputs = { color = "c.color" }', 'outputs = { a = "b.color", b = "c.color" }')
    swapped = CHAIN.replace('outputs = { color = "c.color" }', 'outputs = { a = "c.color", b = "b.color" }')
    hashes = [pipeline_hash(parse_pipeline(text)) for text in (two, swapped)]
    assert hashes[0] != hashes[1]
    assert pipeline_hash(parse_pipeline(two.replace('name = "chain"', 'name = "other"\ndoc = "a doc"'))) == hashes[0]
    assert pipeline_hash(parse_pipeline(two, overrides=["b.levels=5"])) == hashes[0]  # (5: the default)
    assert pipeline_hash(parse_pipeline(two, overrides=["b.levels=3"])) != hashes[0]
    reordered = CHAIN.replace('outputs = { color = "c.color" }', 'outputs = { b = "c.color", a = "b.color" }')
    assert pipeline_hash(parse_pipeline(reordered)) == hashes[0]
    # Two nodes that do not depend on each other, listed either way: run in name order both times.
    d_node = '[nodes.d]\ntype = "toon"\ninputs = { ndotl = "gbuffer.ndotl" }\nparams = { levels = 2 }\n\n'
    b_node = '[nodes.b]\ntype = "toon"\ninputs = { ndotl = "gbuffer.ndotl" }\n\n'
    assert b_node in two
    both = two.replace('b = "c.color" }', 'b = "c.color", d = "d.color" }')
    listed = [both + "\n" + d_node, both.replace("[nodes.c]", d_node + "[nodes.c]")]  # d last, d first
    assert [parse_pipeline(text).order for text in listed] == [["b", "d", "c"]] * 2
    assert pipeline_hash(parse_pipeline(listed[0])) == pipeline_hash(parse_pipeline(listed[1]))


def test_syntax_errors_are_one_issue():
    assert [i.kind for i in issues_of("[pipeline\nname=")] == ["syntax"]


def gooch_chain(length: int) -> str:
    """gooch → composite → … → composite: g0 shades, each g<i> lays lines (N·L) over the one before."""
    lines = ['[pipeline]', 'outputs = { color = "out.color" }',
             "[nodes.g0]", 'type = "gooch"', 'inputs = { normal = "gbuffer.normal", ndotl = "gbuffer.ndotl", '
             'view = "gbuffer.view" }']
    previous = "g0.color"
    for index in range(1, length):
        lines += [f"[nodes.g{index}]", 'type = "composite"', f'inputs = {{ base = "{previous}", lines = "gbuffer.ndotl" }}',
                  f"params = {{ line_color = [{index / length}, 0.2, 0.3] }}"]
        previous = f"g{index}.color"
    lines += ["[nodes.out]", 'type = "composite"', f'inputs = {{ base = "{previous}" }}']
    return "\n".join(lines)


def test_pool_reuse_keeps_a_chain_at_two_live_textures():
    plan = parse_pipeline(gooch_chain(5)).plan()
    assert [s.node.name for s in plan.steps] == ["g0", "g1", "g2", "g3", "g4", "out"]
    # Each step writes its output while its input is still live, then frees the input.
    assert plan.peak_live_textures() == 2
    assert [str(r) for r in plan.steps[2].release] == ["g1.color"]


def test_lifetimes_release_each_texture_after_its_last_reader():
    plan = parse_pipeline(CHAIN).plan()
    released = {step.node.name: [str(r) for r in step.release] for step in plan.steps}
    assert released["c"] == ["b.color", "gbuffer.ndotl"]
    assert released["b"] == ["gbuffer.coverage"]  # toon's default coverage input, read by it alone


def test_bundled_pipelines_are_valid_and_named_after_their_shading_node():
    bundled = bundled_pipelines()
    assert {"toon", "gooch", "hatching"} <= set(bundled)
    for name in ("toon", "gooch", "hatching"):
        pipeline = load_pipeline(name)
        assert name in pipeline.nodes and pipeline.nodes[name].type.name == name
        assert list(pipeline.outputs) == ["color"]
        assert pipeline.doc


def test_every_node_shader_matches_its_declaration():
    from npr_post.graph.node_types import check_glsl_signature
    from npr_post.nodes import REGISTRY
    from npr_post.core.resources import shader_source

    for node in REGISTRY.values():
        assert check_glsl_signature(node, shader_source(node.shader_file)) is None


def test_loading_a_pipeline_imports_no_gl_opencv_or_exr():
    """The import contracts see every import statement; this sees what really loads."""
    code = ("import sys, npr_post, npr_post.nodes; npr_post.nodes.load_pipeline('comic'); "
            "print(sorted(m for m in ('moderngl', 'cv2', 'OpenEXR', 'trimesh') if m in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == "[]"


@pytest.mark.parametrize("type_name", sorted(REGISTRY))
def test_every_node_declares_its_tolerance_and_an_example(type_name):
    """A new node touches its declaration, shader and tests only: the harness and the
    benchmarks read the tolerance and the example wiring from the declaration."""
    node_type = REGISTRY[type_name]
    assert set(node_type.tolerance) == {s.name for s in node_type.outputs}
    for tolerance in node_type.tolerance.values():
        assert tolerance.atol > 0 and tolerance.source
    required = {s.name for s in node_type.inputs if not s.optional and not s.default}
    assert required <= set(node_type.example)
    pipeline = parse_pipeline(node_type.example_toml())
    assert set(pipeline.outputs) == {s.name for s in node_type.outputs}


def test_a_host_pass_is_never_a_nodes_last():
    """The node's outputs come from a shader (where PNG colour is encoded), so a declaration
    whose last pass runs on the host is refused."""
    from dataclasses import replace

    from npr_post.graph.node_types import Stage
    from npr_post.nodes.clean_strokes import CLEAN_STROKES

    keep = CLEAN_STROKES.stages[0]
    with pytest.raises(ValueError, match="last pass runs on the host"):
        replace(CLEAN_STROKES, stages=(Stage(keep.function, keep.reads, CLEAN_STROKES.outputs, keep.params,
                                             host=keep.host),))
