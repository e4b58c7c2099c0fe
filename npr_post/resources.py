"""Where the files that ship with the package are: shaders and bundled meshes.

Installed, they are subpackages (`npr_post/shaders`, `npr_post/data`); in a source
checkout they are the repository's top-level `shaders/` and `data/` folders.
"""

from __future__ import annotations

from pathlib import Path

_PACKAGE = Path(__file__).resolve().parent


def resource_dir(name: str) -> Path:
    """Folder of a shipped resource kind: 'shaders' or 'data'."""
    installed = _PACKAGE / name
    return installed if installed.is_dir() else _PACKAGE.parent / name


def shader_source(filename: str) -> str:
    """Text of a GLSL file in shaders/, with `#include "x.glsl"` lines expanded once."""
    folder = resource_dir("shaders")
    seen: set[str] = set()

    def expand(name: str) -> str:
        lines = []
        for line in (folder / name).read_text().splitlines():
            stripped = line.strip()
            if stripped.startswith("#include"):
                include = stripped.split('"')[1]
                if include not in seen:
                    seen.add(include)
                    lines.append(expand(include))
                continue
            lines.append(line)
        return "\n".join(lines)

    return expand(filename) + "\n"


def bundled_mesh(name: str) -> Path | None:
    """Path of a mesh shipped in data/ by its stem (`spot`), else None."""
    if "/" in name or "\\" in name:
        return None
    for path in sorted(resource_dir("data").glob(f"{name}.*")):
        if path.suffix.lower() in (".obj", ".ply", ".stl", ".glb", ".gltf", ".off"):
            return path
    return None
