"""Where the files that ship with the package are: shaders, pipelines and bundled meshes.

Installed, they are folders inside the package (`npr_post/shaders`, …); in a source
checkout they are the repository's top-level `shaders/`, `pipelines/` and `data/`.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def resource_dir(name: str) -> Path:
    """Folder of a shipped resource kind: 'shaders', 'pipelines' or 'data'."""
    installed = _PACKAGE / name
    return installed if installed.is_dir() else _PACKAGE.parent / name


def shader_source(filename: str) -> str:
    """Text of a GLSL file in shaders/, with its `#include "x.glsl"` lines expanded."""
    return expand_includes((resource_dir("shaders") / filename).read_text())


def expand_includes(text: str) -> str:
    """Replace `#include "x.glsl"` lines by shaders/x.glsl, each file once."""
    folder = resource_dir("shaders")
    seen: set[str] = set()

    def expand(source: str) -> str:
        lines = []
        for line in source.splitlines():
            stripped = line.strip()
            if stripped.startswith("#include"):
                include = stripped.split('"')[1]
                if include not in seen:
                    seen.add(include)
                    lines.append(expand((folder / include).read_text()))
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
