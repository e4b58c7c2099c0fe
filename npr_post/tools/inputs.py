"""What every command that runs a pipeline does first: turn INPUT (a mesh or a G-buffer
EXR) into a G-buffer on the GPU, with the camera, light and EXR options applied.

    >>> loaded = load_input("spot", pipeline, CameraOptions(size=(512, 512)))
    >>> with loaded.gpu:
    ...     images = loaded.stylizer.run(pipeline, loaded.gpu)

Decisions made here, once for every command: an INPUT is an EXR when its bytes say so
(or its name ends in .exr), else a mesh or a bundled mesh name; a mesh gets the
silhouette pass only when the pipeline reads `gbuffer.silhouette` (or a caller asks
for a width, as tune's 1-px reference does); what the EXR reader assumed is logged.
"""

from __future__ import annotations

import logging
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from npr_post.core.camera import (DEFAULT_AZIMUTH, DEFAULT_ELEVATION, DEFAULT_FOV, DEFAULT_LIGHT, DEFAULT_SIZE,
                                  Camera, camera_from, orbit_camera)
from npr_post.core.errors import InputError, UsageError, not_a_file
from npr_post.core.gbuffer import ROLES, GBuffer
from npr_post.core.units import DEFAULT_LINE_WIDTH
from npr_post.graph.pipeline import SOURCE, Pipeline
from npr_post.gpu.device import GpuDevice
from npr_post.gpu.stylizer import Stylizer
from npr_post.gpu.textures import GpuGBuffer
from npr_post.io.exr import MAX_MEGAPIXELS, is_exr_file
from npr_post.io.gbuffer_file import read_gbuffer
from npr_post.io.mesh import Mesh, load_mesh, resolve_mesh_path

log = logging.getLogger("npr_post")


# The least N×N that makes a silhouette's alpha follow the covered area: with each supersample's
# share from 4x multisampling (gpu/area_pass.py), the mean absolute error on an analytic sphere's
# rim is 0.025 at N = 2, 0.014 at N = 3, 0.009 at N = 4 (0.20 at N = 1; tests/test_samples.py).
DEFAULT_SAMPLES = 2
MAX_SAMPLES = 8


@dataclass(frozen=True)
class FileCamera:
    """Another G-buffer file's camera (`--camera-from`, io.gbuffer_file.read_camera): OpenGL-
    convention matrices and the file's display-window size."""

    path: Path
    world_to_camera: np.ndarray
    world_to_ndc: np.ndarray
    size: tuple[int, int]


@dataclass(frozen=True)
class CameraOptions:
    """How a mesh input is seen and lit (SPEC §4's camera and light flags).

    With `camera_from`, the pose and lens are that file's and `size` (None: the file's) is the
    image size; azimuth, elevation, distance, fov, projection, ortho_height, look_at and up are
    then unused (the command line refuses them together)."""

    size: tuple[int, int] | None = DEFAULT_SIZE  # None: DEFAULT_SIZE, or camera_from's size
    azimuth: float = DEFAULT_AZIMUTH
    elevation: float = DEFAULT_ELEVATION
    distance: float | None = None  # bounding-sphere radii; None frames the whole mesh
    fov: float = DEFAULT_FOV
    light: tuple[float, float, float] | None = None  # None: DEFAULT_LIGHT for meshes, the file's for EXRs
    crease_angle: float | None = None
    silhouette_width: str = DEFAULT_LINE_WIDTH
    # N×N samples per pixel for the colour outputs of a mesh input (SPEC §4 --samples); None:
    # DEFAULT_SAMPLES for a mesh, 1 for an EXR (which holds one sample per pixel).
    samples: int | None = None
    projection: str = "perspective"  # or "orthographic"
    ortho_height: float | None = None  # world units; None frames the mesh
    look_at: tuple[float, float, float] | None = None  # world; None: the bounding sphere's centre
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)  # world
    camera_from: FileCamera | None = None

    @property
    def image_size(self) -> tuple[int, int]:
        if self.size is not None:
            return self.size
        return self.camera_from.size if self.camera_from is not None else DEFAULT_SIZE

    def camera(self, mesh: Mesh) -> Camera:
        centre, radius = mesh.bounding_sphere()
        if self.camera_from is not None:
            return camera_from(self.camera_from.world_to_camera, self.camera_from.world_to_ndc, self.image_size,
                               centre, radius)
        return orbit_camera(centre, radius, size=self.image_size, azimuth=self.azimuth, elevation=self.elevation,
                            distance=self.distance, fov_y=self.fov, projection=self.projection,
                            ortho_height=self.ortho_height, target=self.look_at, up=self.up)


@dataclass(frozen=True)
class ExrOptions:
    """How a G-buffer EXR is read (the EXR flags)."""

    view: str | None = None
    mapping: dict[str, str] = field(default_factory=dict)  # role → channel names
    depth_convention: str | None = None
    normal_space: str | None = None
    max_megapixels: float = MAX_MEGAPIXELS


def parse_mapping(texts: list[str]) -> dict[str, str]:
    """`--map ROLE=CHANNEL[,…]` texts → {role: channels}."""
    mapping = {}
    for text in texts:
        role, sep, channels = text.partition("=")
        if not sep or role not in ROLES or not channels:
            raise UsageError(f"--map '{text}': expected ROLE=CHANNEL with ROLE one of {', '.join(ROLES)}")
        mapping[role] = channels
    return mapping


def input_path(text: str) -> tuple[Path, bool]:
    """(path, is_exr): an EXR by its bytes or its name, else a mesh file or bundled mesh."""
    path = Path(text)
    if path.suffix.lower() == ".exr" or (path.is_file() and is_exr_file(path)):
        return path, True
    return resolve_mesh_path(text), False


def read_exr(path: Path, options: ExrOptions, relight: bool = False, roles: set[str] | None = None,
             on_layout=None) -> GBuffer:
    """A G-buffer EXR with the options applied; what was assumed is logged as a warning.
    roles: those the pipeline reads (the silhouette, beauty and albedo are skipped unless read).
    on_layout: see npr_post.io.exr.load_gbuffer."""
    if not path.is_file():
        raise InputError(f"G-buffer file '{path}' {not_a_file(path)}")
    notes: list[str] = []
    gbuffer = read_gbuffer(path, view=options.view, mapping=options.mapping,
                           depth_convention=options.depth_convention, normal_space=options.normal_space,
                           max_megapixels=options.max_megapixels, assumptions=notes, relight=relight, roles=roles,
                           on_layout=on_layout)
    for note in notes:
        log.warning("assumed: %s", note)
    return gbuffer


@dataclass
class LoadedInput:
    """INPUT on the GPU: the stylizer that holds it, the G-buffer (release it when done)
    and the file it came from."""

    stylizer: Stylizer
    gpu: GpuGBuffer
    source: Path
    is_exr: bool
    mesh: Mesh | None = None  # a mesh input, as loaded


def load_input(text: str, pipeline: Pipeline, camera: CameraOptions = CameraOptions(),
               exr: ExrOptions = ExrOptions(), device: GpuDevice | None = None,
               silhouette_width: str | None = None, fuse: bool = True, roles: set[str] | None = None,
               prepare=None) -> LoadedInput:
    """Load INPUT onto the GPU for `pipeline`.

    A mesh gets the silhouette pass at `camera.silhouette_width` when the pipeline reads
    it, or at `silhouette_width` when that is given. fuse=False: one GPU pass per node pass.
    roles: of an EXR's optional roles (silhouette, beauty, albedo), those to assemble (None:
    all the file has; stylize passes the pipeline's sources, tune keeps the silhouette).
    prepare(stylizer, size, **gbuffer): called while the input loads with what Stylizer.reserve
    needs to allocate the textures ahead: the output size and, for an EXR, once its header is
    read, `upload_roles`; for a mesh, `render` (stylize reserves then)."""
    source, is_exr = input_path(text)
    if is_exr and camera.samples not in (None, 1):
        raise UsageError(f"--samples {camera.samples} needs a mesh input: '{source}' holds one sample per pixel")
    if is_exr:
        # Decode on a thread while this one makes the GL context (OpenEXR's File lets go of the
        # GIL while it decodes: README, "Benchmarks"): the 1080p comic process took
        # 783 → 677 ms (timed by hand), with only the pipeline's roles assembled. Allocating the textures
        # (`prepare`) overlaps it too.
        header = Future()
        with ThreadPoolExecutor(1, thread_name_prefix="npr-read") as reader:
            decoding = reader.submit(read_exr, source, exr, relight=camera.light is not None, roles=roles,
                                     on_layout=lambda layout: header.set_result(preparable(layout)))
            stylizer = Stylizer(device, fuse)
            if prepare is not None:
                when_header(header, decoding, lambda size, roles: prepare(stylizer, size, upload_roles=roles))
            gbuffer = decoding.result()
        return LoadedInput(stylizer, stylizer.upload(gbuffer, camera.light), source, True)
    # The mesh loads on a thread too (trimesh's parsing, the normals), while this one makes the
    # context and allocates the textures, whose sizes do not depend on the mesh. (A mesh that
    # fails to load fails after trimesh's import, so its textures are made first: such a
    # process took 0.65–0.7 → 0.8–1.2 s here, timed by hand, mostly freeing them at exit.)
    with ThreadPoolExecutor(1, thread_name_prefix="npr-read") as reader:
        loading = reader.submit(load_mesh, source, camera.crease_angle)
        stylizer = Stylizer(device, fuse)
        if prepare is not None:
            width, _, samples, albedo = _render_choices(pipeline, camera, silhouette_width)
            prepare(stylizer, camera.image_size,
                    render=dict(samples=samples, silhouette=width is not None, albedo=albedo))
        mesh = loading.result()
    return LoadedInput(stylizer, render_mesh(stylizer, mesh, pipeline, camera, silhouette_width), source, False,
                       mesh)


# The largest G-buffer whose textures are allocated while its pixels decode (8K UHD): a damaged
# file fails only in the decode, and above this the time its textures took could outweigh the
# overlap; those are allocated after the decode, as the upload needs them.
PREPARE_MAX_PIXELS = 7680 * 4320


def preparable(layout, windowed: bool = False) -> tuple[tuple[int, int], set[str]] | None:
    """(size, roles) of a header whose textures may be allocated ahead: the image is at most
    PREPARE_MAX_PIXELS and every part's data fills its display window (a renderer's file; a
    header that claims a window its data does not fill is not trusted that far), or, with
    `windowed` (a batch, whose later frames take the same textures), any windows."""
    width, height = layout.size
    if width * height > PREPARE_MAX_PIXELS or (
            not windowed and any(p.data_window != p.display_window for p in layout.parts)):
        return None
    return layout.size, set(layout.roles)


def when_header(header: Future, reading: Future, reserve) -> None:
    """Wait until the reader has an EXR's header (`header`: preparable's answer) or has
    finished, then `reserve(size, roles)`: not for a file that failed before its header was
    checked, nor one not worth it (None)."""
    wait([header, reading], return_when=FIRST_COMPLETED)
    if header.done() and header.result() is not None:
        reserve(*header.result())


def render_mesh(stylizer: Stylizer, mesh: Mesh, pipeline: Pipeline, camera: CameraOptions,
                silhouette_width: str | None = None, gpu_mesh=None) -> GpuGBuffer:
    """The mesh's G-buffer for `pipeline`, seen through `camera`: the silhouette pass when the
    pipeline reads it (or `silhouette_width` is given), the albedo pass when it reads that, at
    the camera's samples (DEFAULT_SAMPLES when None). `gpu_mesh`: the mesh already uploaded
    (a turntable draws it once per frame)."""
    silhouette_width, by_depth, samples, albedo = _render_choices(pipeline, camera, silhouette_width)
    return stylizer.render(gpu_mesh or mesh, camera.camera(mesh), camera.light or DEFAULT_LIGHT, silhouette_width,
                           samples, albedo=albedo, silhouette_by_depth=by_depth)


def _render_choices(pipeline: Pipeline, camera: CameraOptions, silhouette_width: str | None):
    """(silhouette width or None, its width by depth, samples, albedo): how render_mesh draws a
    mesh for `pipeline`, which load_input's reservation allocates for before the mesh loads."""
    silhouette_width, by_depth = mesh_silhouette(pipeline, camera, silhouette_width)
    samples = DEFAULT_SAMPLES if camera.samples is None else camera.samples
    return silhouette_width, by_depth, samples, "albedo" in pipeline.sources()


def mesh_silhouette(pipeline: Pipeline, camera: CameraOptions, silhouette_width: str | None = None) \
        -> tuple[str | None, tuple[float, float, float] | None]:
    """How render_mesh draws a mesh's silhouette for `pipeline`: its width (None: no
    silhouette pass) and its width by depth, (near_depth, far_depth, far_width) or None. Both
    depend on parameters, so a caller that changes parameters on one G-buffer (serve) asks
    again to know when the G-buffer must be drawn anew."""
    by_depth = None
    if silhouette_width is None and "silhouette" in pipeline.sources():
        # What the nodes reading the silhouette ask for (NodeType.silhouette): a node that redraws
        # it at its own width (sobel_edges' silhouette_width) gets it drawn at that width here, as
        # a mesh needs no proximity to redraw from; the widest wins. The first that thins its
        # lines with depth sets the silhouette's width by depth (one silhouette, one setting).
        asked = [spec.type.silhouette(spec.params) for spec in pipeline.nodes.values()
                 if spec.type.silhouette is not None
                 and any(ref.node == SOURCE and ref.socket == "silhouette" for ref in spec.inputs.values())]
        widths = [float(width) for width, _ in asked if width is not None]
        silhouette_width = f"{max(widths):g}" if widths else camera.silhouette_width
        by_depth = next((depth for _, depth in asked if depth is not None), None)
    return silhouette_width, by_depth
