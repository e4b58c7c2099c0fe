"""`npr-post stylize`: run a pipeline on INPUT and write its named outputs.

    >>> targets = output_targets(pipeline, "out.png", ["edges=lines.png"])
    >>> written = stylize("spot", pipeline, targets, CameraOptions(size=(512, 512)))

Every output path is checked (image type, not an input, folder exists) before any
GPU work; colour outputs go to PNG/JPEG as 8-bit sRGB with straight alpha and to
EXR as premultiplied linear float, data outputs as they are.
"""

from __future__ import annotations

from pathlib import Path

from npr_post.core.errors import UsageError
from npr_post.graph.pipeline import Pipeline, suggest
from npr_post.io.atomic import check_output, write_batch
from npr_post.io.images import check_image_path, write_output, write_srgb8
from npr_post.tools.inputs import CameraOptions, ExrOptions, input_path, load_input


def output_targets(pipeline: Pipeline, color_path: str | Path, extra: list[str] = ()) -> dict[str, Path]:
    """{output name: path}: `color_path` for 'color', then each `NAME=PATH` of `extra`;
    every problem is reported at once."""
    problems = []
    targets: dict[str, Path] = {}
    if "color" not in pipeline.outputs:
        problems.append(f"pipeline '{pipeline.name}' has no 'color' output for -o (it has: "
                        f"{', '.join(pipeline.outputs)})")
    else:
        targets["color"] = Path(color_path)
    for text in extra:
        name, sep, path = text.partition("=")
        if not sep or not name or not path:
            problems.append(f"--output '{text}': expected NAME=PATH (use -o for the color output)")
        elif name not in pipeline.outputs:
            problems.append(f"--output '{text}': pipeline '{pipeline.name}' has no output '{name}'"
                            f"{suggest(name, pipeline.outputs)} (it has: {', '.join(pipeline.outputs)})")
        elif name in targets:
            problems.append(f"--output '{text}': output '{name}' is already written to '{targets[name]}'")
        else:
            targets[name] = Path(path)
    paths = [p.resolve() for p in targets.values()]
    if len(set(paths)) < len(paths):
        problems.append("two outputs would be written to the same file")
    if problems:
        raise UsageError("; ".join(problems))
    return targets


def stylize(input_text: str, pipeline: Pipeline, targets: dict[str, Path], camera: CameraOptions = CameraOptions(),
            exr: ExrOptions = ExrOptions(), device=None, fuse: bool = True) -> dict[str, Path]:
    """Stylise INPUT through `pipeline` and write each target; returns {name: path written}."""
    source, _ = input_path(input_text)
    inputs = [source, Path(pipeline.source)]
    for path in targets.values():
        check_image_path(path)
        check_output(path, inputs)
    encoded = encoded_outputs(pipeline, targets)
    names = set(targets)
    loaded = load_input(input_text, pipeline, camera, exr, device, fuse=fuse, roles=pipeline.sources(),
                        prepare=lambda stylizer, size, **gbuffer: stylizer.reserve(pipeline, size, names, encoded,
                                                                                    **gbuffer))
    with loaded.gpu:
        images = loaded.stylizer.run(pipeline, loaded.gpu, names=names, encoded=encoded)
    write_images(pipeline, targets, images, encoded, inputs)
    return dict(targets)


def encoded_outputs(pipeline: Pipeline, targets: dict[str, Path]) -> set[str]:
    """The outputs the last shader encodes: colour going to PNG becomes 8-bit sRGB with straight
    alpha on the GPU (read back at a quarter of the bytes, no float conversion on the CPU); EXR
    and JPEG colour is read back as float (premultiplied; JPEG is flattened over white)."""
    return {name for name, path in targets.items()
            if pipeline.output_is_color(name) and Path(path).suffix.lower() == ".png"}


def write_images(pipeline: Pipeline, targets: dict[str, Path], images: dict, encoded: set[str], inputs) -> None:
    """Write every target from `images` (Stylizer.run's), all replaced together or none."""
    with write_batch():
        for name, path in targets.items():
            if name in encoded:
                write_srgb8(path, images[name], inputs)
            else:
                write_output(path, images[name], pipeline.output_format(name), inputs=inputs,
                             color=pipeline.output_is_color(name))
