"""`npr-post render`: a mesh's G-buffer (SPEC §2) into an EXR file."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from npr_post.core.camera import DEFAULT_LIGHT
from npr_post.core.errors import UsageError
from npr_post.gpu.device import default_device
from npr_post.gpu.stylizer import render_gbuffer
from npr_post.gpu.textures import check_size
from npr_post.io.atomic import check_output
from npr_post.io.gbuffer_file import write_gbuffer
from npr_post.io.mesh import load_mesh, resolve_mesh_path
from npr_post.tools.inputs import CameraOptions


@dataclass(frozen=True)
class RenderReport:
    path: Path
    width: int
    height: int
    triangles: int
    coverage: float  # share of pixels on the surface


def render(mesh_name: str, output: str | Path, camera: CameraOptions = CameraOptions(),
           compression: str = "zip", device=None, autocrop: bool = False) -> RenderReport:
    """Render the mesh (a path or a bundled name) and write its G-buffer, silhouette included."""
    output = Path(output)
    if output.suffix.lower() != ".exr":
        raise UsageError(f"render writes an EXR file; '{output}' does not end in .exr")
    mesh_path = resolve_mesh_path(mesh_name)
    check_output(output, [mesh_path])
    # The mesh loads on a thread while this one makes the context and allocates the G-buffer's
    # targets (their size does not depend on the mesh; see Stylizer.reserve).
    with ThreadPoolExecutor(1, thread_name_prefix="npr-read") as reader:
        loading = reader.submit(load_mesh, mesh_path, camera.crease_angle)
        device = device or default_device()
        try:
            check_size(device.ctx, *camera.image_size)
        except UsageError:
            pass  # the render says why
        else:
            device.pool.reserve(camera.image_size, device.gbuffer_pass.keys(
                silhouette=camera.silhouette_width is not None, proximity=True, albedo=True))
        mesh = loading.result()
    view = camera.camera(mesh)
    gbuffer = render_gbuffer(mesh, view, camera.light or DEFAULT_LIGHT, device, camera.silhouette_width)
    write_gbuffer(gbuffer, output, compression, inputs=[mesh_path], autocrop=autocrop)
    return RenderReport(output, view.width, view.height, mesh.triangle_count, float(gbuffer.coverage.mean()))
