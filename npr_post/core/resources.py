"""Where the files that ship with the package are: shaders, pipelines and bundled meshes.

Installed, they are folders inside the package (`npr_post/shaders`, …); in a source
checkout they are the repository's top-level `shaders/`, `pipelines/` and `data/`.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent.parent  # npr_post/


def resource_dir(name: str) -> Path:
    """Folder of a shipped resource kind: 'shaders', 'pipelines', 'data' or 'web'."""
    installed = _PACKAGE / name
    return installed if installed.is_dir() else _PACKAGE.parent / name


@lru_cache(maxsize=None)
def _shader_file(filename: str) -> str:
    """A shader file's text, read once per process (node shaders are generated every run)."""
    return (resource_dir("shaders") / filename).read_text()


def shader_source(filename: str) -> str:
    """Text of a GLSL file in shaders/, with its `#include "x.glsl"` lines expanded."""
    return expand_includes(_shader_file(filename))


def with_define(source: str, name: str, value: str = "1") -> str:
    """GLSL `source` with `#define name value` right after its `#version 450 core` line."""
    version = "#version 450 core\n"
    assert version in source, "a shader without a #version 450 core line"
    return source.replace(version, f"{version}#define {name} {value}\n", 1)


def expand_includes(text: str) -> str:
    """Replace `#include "x.glsl"` lines by shaders/x.glsl, each file once."""
    seen: set[str] = set()

    def expand(source: str) -> str:
        lines = []
        for line in source.splitlines():
            stripped = line.strip()
            if stripped.startswith("#include"):
                include = stripped.split('"')[1]
                if include not in seen:
                    seen.add(include)
                    lines.append(expand(_shader_file(include)))
                continue
            lines.append(line)
        return "\n".join(lines)

    return expand(text) + "\n"


def bundled_mesh(name: str) -> Path | None:
    """Path of a mesh shipped in data/ by its stem (`spot`), else None."""
    if "/" in name or "\\" in name:
        return None
    for path in sorted(resource_dir("data").glob(f"{name}.*")):
        if path.suffix.lower() in (".obj", ".ply", ".stl", ".glb", ".gltf", ".off"):
            return path
    return None
