"""Loading meshes into one flat, validated triangle soup for the G-buffer pass.

Formats: OBJ, PLY, STL, OFF and glTF/GLB through trimesh; quads are triangulated.
A scene with several objects (glTF nodes, OBJ objects) keeps each object apart
through `object_id` (1, 2, …; 0 is the background's id in the G-buffer).

World coordinates are the file's own units (glTF node transforms applied); the
rest position `rest` is each object's own, untransformed coordinates (the G-buffer's
`Pref`). Meshes are assumed +Y up, as OBJ and glTF are.

What is repaired, and said in the log: degenerate faces (repeated indices or zero
area) are dropped and counted; missing or unusable normals become smooth,
angle-weighted vertex normals over positions welded across UV seams; missing UVs
become the generated `planar_*` mapping below.
"""

from __future__ import annotations

import logging
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from npr_post.core.budget import require
from npr_post.core.errors import InputError, first_line, not_a_file
from npr_post.core.resources import bundled_mesh

log = logging.getLogger("npr_post")

MESH_SUFFIXES = (".obj", ".ply", ".stl", ".off", ".glb", ".gltf")
# --crease-angle's corner pairs (Σ valence² over vertices): 30M is about 1 GB of work arrays.
MAX_CREASE_PAIRS = 30_000_000
_AXES = "xyz"
# float32 rendering squares coordinates (distances, the bounding sphere): beyond this they overflow.
MAX_COORDINATE = 1e18
DEFAULT_ALBEDO = 0.8  # SPEC §2: the surface colour when a mesh says none
MAX_TEXTURE_PIXELS = 8192 * 8192
# The strongest albedo source present names the mesh's (npr_post/albedoSource).
_SOURCE_RANK = ("default", "vertex", "material", "texture")


@dataclass
class Mesh:
    """Triangles ready to draw; V vertices, F faces.

    positions  (V, 3) float32  world position (file units)
    rest       (V, 3) float32  object-space rest position (Pref)
    normals    (V, 3) float32  unit vertex normals, world space
    uvs        (V, 2) float32  texture coordinates
    object_id  (V,)   float32  1-based object index
    faces      (F, 3) uint32   indices into the vertex arrays
    """

    positions: np.ndarray
    rest: np.ndarray
    normals: np.ndarray
    uvs: np.ndarray
    object_id: np.ndarray
    faces: np.ndarray
    uv_source: str = "mesh"
    name: str = "mesh"
    object_names: list[str] = field(default_factory=list)
    dropped_faces: int = 0
    # Surface colour (SPEC §2 albedo): a linear RGB factor per vertex (the material's base
    # colour, the vertex colours, or 0.8 grey), times the object's texture where it has one.
    albedo: np.ndarray | None = None  # (V, 3) float32 linear
    textures: list = field(default_factory=list)  # (h, w, 4) uint8 sRGB images, top row first
    object_texture: list[int] = field(default_factory=list)  # per object: index into textures, or −1
    object_faces: list[tuple[int, int]] = field(default_factory=list)  # per object: (first face, count)
    albedo_source: str = "default"  # "texture", "material", "vertex" or "default" (SPEC §2)

    def __post_init__(self):
        if self.albedo is None:
            self.albedo = np.full((len(self.positions), 3), DEFAULT_ALBEDO, dtype=np.float32)
        if not self.object_faces:
            self.object_faces = [(0, int(self.faces.shape[0]))]
            self.object_texture = [-1]

    @property
    def triangle_count(self) -> int:
        return int(self.faces.shape[0])

    def bounding_sphere(self) -> tuple[np.ndarray, float]:
        """Centre and radius of a sphere around the vertices the faces use.

        Centre = middle of their bounding box (unused vertices never move the framing).
        """
        mask = np.zeros(len(self.positions), bool)
        mask[self.faces.ravel()] = True  # O(F), where np.unique would sort the indices
        used = self.positions[mask].astype(np.float64)
        lo, hi = used.min(axis=0), used.max(axis=0)
        centre = (lo + hi) / 2.0
        radius = float(np.sqrt(((used - centre) ** 2).sum(axis=1).max()))
        if radius <= 0.0:
            radius = 1.0
        return centre, radius


def resolve_mesh_path(name: str | Path) -> Path:
    """A path as given, or the name of a bundled mesh (`spot`) when no such file exists."""
    path = Path(name)
    if path.exists():
        return path
    bundled = bundled_mesh(str(name))
    if bundled is not None:
        return bundled
    raise InputError(f"mesh file '{name}' does not exist")


def load_mesh(path: str | Path, crease_angle: float | None = None) -> Mesh:
    """Read a mesh file, validate it and return it as a `Mesh`.

    crease_angle (degrees): when normals are generated, faces meeting at more than this
    angle do not share them, so CAD edges stay sharp (None: smooth everywhere).
    Raises InputError with one line naming the file and the problem.
    """
    path = resolve_mesh_path(path)
    if not path.is_file():
        raise InputError(f"mesh '{path}' {not_a_file(path)}")
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise InputError(f"mesh '{path}': unsupported format '{suffix or path.name}' "
                         f"(use one of {', '.join(MESH_SUFFIXES)})")
    data = path.read_bytes()
    if not data.strip():
        raise InputError(f"mesh '{path}' is empty")
    _check_encoding(path, suffix, data)

    import trimesh

    try:
        # OBJ: every `o` object and `g` group is an object of its own (its own id).
        split = {"split_objects": True, "split_groups": True} if suffix == ".obj" else {}
        scene = trimesh.load(str(path), force="scene", process=False, resolver=_folder_resolver(path), **split)
    except IndexError as exc:
        raise InputError(f"mesh '{path}': a face refers to a vertex that does not exist ({exc})") from exc
    except Exception as exc:  # trimesh's loaders raise many kinds for damaged files
        raise InputError(f"mesh '{path}' could not be parsed as {suffix[1:].upper()}: {first_line(exc)}") from exc

    objects = _scene_objects(scene, _obj_materials(path) if suffix == ".obj" else None)
    if not objects:
        raise InputError(f"mesh '{path}' contains no triangles")
    return _assemble(path, objects, crease_angle)



def _check_encoding(path: Path, suffix: str, data: bytes) -> None:
    """Refuse binary garbage in text formats before a parser guesses at it."""
    if suffix == ".stl":
        # Binary STL: 80-byte header, uint32 count, 50 bytes a triangle.
        if len(data) >= 84:
            count = int.from_bytes(data[80:84], "little")
            if 84 + 50 * count == len(data):
                return
        if not data.lstrip().lower().startswith(b"solid"):
            raise InputError(f"mesh '{path}' is neither binary STL (size does not match its triangle count) "
                             "nor ASCII STL (no 'solid' header)")
        suffix = ".txt"
    if suffix == ".ply":
        if not data.startswith(b"ply"):
            raise InputError(f"mesh '{path}' is not a PLY file (it does not start with 'ply')")
        _check_ply_counts(path, data)
        return
    if suffix in (".glb",):
        return
    if b"\x00" in data:
        raise InputError(f"mesh '{path}' is not a text {suffix[1:].upper()} file (it contains binary data)")
    try:
        data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"mesh '{path}' is not UTF-8 text (invalid byte at offset {exc.start})") from None


def _check_ply_counts(path: Path, data: bytes) -> None:
    """Refuse a PLY whose header claims more elements than the file can hold (a parser would
    allocate for the claim): ASCII needs a line per element, binary at least 1 byte each."""
    end = data.find(b"end_header")
    if end < 0:
        raise InputError(f"mesh '{path}': its PLY header has no end_header")
    header = data[:end].decode("ascii", "replace").split("\n")
    ascii_format = any(line.split()[:2] == ["format", "ascii"] for line in header if line.strip())
    claimed = 0
    for line in header:
        words = line.split()
        if len(words) == 3 and words[0] == "element":
            if not words[2].isdigit():
                raise InputError(f"mesh '{path}': PLY element '{words[1]}' has the count '{words[2]}'")
            claimed += int(words[2])
    body = data[end + len(b"end_header"):]
    present = len([line for line in body.split(b"\n") if line.strip()]) if ascii_format else len(body)
    if claimed > present:
        what = "lines" if ascii_format else "bytes"
        raise InputError(f"mesh '{path}': its PLY header claims {claimed:,} elements but the file holds "
                         f"{present:,} {what}: truncated or damaged")


def mesh_from_arrays(vertices, faces, normals=None, uvs=None, name: str = "mesh",
                     crease_angle: float | None = None) -> Mesh:
    """A `Mesh` from arrays (one object), validated and repaired like a loaded file.

    vertices (V, 3), faces (F, 3) integer, optional normals (V, 3) and uvs (V, 2).
    """
    vertices = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        raise InputError(f"mesh '{name}' contains no triangles")
    obj = _Object(name, vertices, vertices, faces,
                  None if normals is None else np.asarray(normals, dtype=np.float64).reshape(-1, 3),
                  None if uvs is None else np.asarray(uvs, dtype=np.float64).reshape(-1, 2))
    return _assemble(Path(name), [obj], crease_angle)


def inside_folder(mesh_path: Path, name: str) -> Path | None:
    """`name` (from an .mtl or a glTF) as a path inside the mesh's own folder tree, or None —
    with a warning — for a `../..` or absolute path, which is never opened."""
    root = mesh_path.resolve().parent
    candidate = Path(str(name).strip())
    target = (root / candidate).resolve()
    if candidate.is_absolute() or (target != root and root not in target.parents):
        log.warning("warning: '%s' names '%s', outside its folder: not read", mesh_path, name)
        return None
    return target


def _folder_resolver(mesh_path: Path):
    """A trimesh resolver that opens only files inside the mesh's own folder tree."""
    import trimesh

    class FolderResolver(trimesh.resolvers.FilePathResolver):
        def get(self, name: str):
            target = inside_folder(mesh_path, name)
            if target is None:
                raise FileNotFoundError(name)
            with open(target, "rb") as handle:
                return handle.read()

    return FolderResolver(str(mesh_path))


def _obj_materials(path: Path) -> dict[str, tuple]:
    """An OBJ's materials from its own `mtllib` files: {name: (Kd or None, texture or None)}.

    Read here rather than from trimesh, which invents a grey 2x2 material for any OBJ with
    UVs. Kd is taken as linear (as Blender does), map_Kd as an sRGB image."""
    import cv2

    materials: dict[str, tuple] = {}
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        if not line.startswith("mtllib"):
            continue
        for library in line.split()[1:]:
            mtl = inside_folder(path, library)
            if mtl is None or not mtl.is_file():
                continue
            name, colour, texture = None, None, None
            for entry in mtl.read_text(encoding="utf-8", errors="replace").splitlines() + ["newmtl"]:
                words = entry.split()
                if not words:
                    continue
                if words[0] == "newmtl":
                    if name is not None:
                        materials[name] = (colour, texture)
                    name, colour, texture = (words[1] if len(words) > 1 else ""), None, None
                elif words[0] == "Kd" and len(words) >= 4:
                    try:
                        colour = np.clip([float(w) for w in words[1:4]], 0.0, 1.0)
                    except ValueError:
                        log.warning("warning: '%s': bad Kd line '%s'", mtl, entry.strip())
                elif words[0] == "map_Kd" and len(words) >= 2:
                    image = inside_folder(path, words[-1])  # options come first; the file is last
                    if image is not None:
                        texture = _read_texture(cv2, image, path)
    return materials


def _read_texture(cv2, image: Path, mesh_path: Path) -> np.ndarray | None:
    """An image file as (h, w, 4) uint8 RGBA, or None with a warning."""
    pixels = cv2.imread(str(image), cv2.IMREAD_UNCHANGED) if image.is_file() else None
    if pixels is None:
        log.warning("warning: '%s': texture '%s' is missing or not an image: not used", mesh_path, image.name)
        return None
    if pixels.shape[0] * pixels.shape[1] > MAX_TEXTURE_PIXELS:
        log.warning("warning: '%s': texture '%s' is over %d megapixels: not used", mesh_path, image.name,
                    MAX_TEXTURE_PIXELS // 1_000_000)
        return None
    if pixels.dtype != np.uint8:
        pixels = (pixels.astype(np.float64) / np.iinfo(pixels.dtype).max * 255).round().astype(np.uint8)
    if pixels.ndim == 2:
        pixels = cv2.cvtColor(pixels, cv2.COLOR_GRAY2RGBA)
    elif pixels.shape[2] == 3:
        pixels = cv2.cvtColor(pixels, cv2.COLOR_BGR2RGBA)
    else:
        pixels = cv2.cvtColor(pixels, cv2.COLOR_BGRA2RGBA)
    return np.ascontiguousarray(pixels)


@dataclass
class _Object:
    name: str
    world: np.ndarray  # (V, 3) float64
    rest: np.ndarray  # (V, 3) float64
    faces: np.ndarray  # (F, 3) int64
    normals: np.ndarray | None  # (V, 3) world space, from the file
    uvs: np.ndarray | None  # (V, 2)
    albedo: np.ndarray | None = None  # (V, 3) linear factor; None: DEFAULT_ALBEDO
    texture: np.ndarray | None = None  # (h, w, 4) uint8 sRGB
    albedo_source: str = "default"
    # Instances of one geometry under the same linear transform share their generated normals.
    instance_key: tuple | None = None


# Bytes a triangle costs from loading to drawing — trimesh's scene, the float64 copies while
# assembling, generated normals, the vertex buffers and the silhouette's edge list — measured:
# 100 instances of a 100k-triangle torus without normals peaked at 5.6 GB resident. Textures
# are counted apart, once per geometry (instances share them).
BYTES_PER_TRIANGLE = 600


def _scene_objects(scene, obj_materials: dict | None = None) -> list[_Object]:
    import trimesh

    triangles = 0
    for node in scene.graph.nodes_geometry:
        triangles += len(getattr(scene.geometry[scene.graph[node][1]], "faces", ()))
    require(triangles * BYTES_PER_TRIANGLE, f"a scene of {triangles:,} triangles (instances counted)",
            "simplify the mesh, draw fewer instances, or raise --max-memory", InputError)
    objects = []
    images: dict = {}  # id of a decoded image → its pixels: instances share one texture
    for node in scene.graph.nodes_geometry:
        transform, geometry_name = scene.graph[node]
        geometry = scene.geometry[geometry_name]
        if not isinstance(geometry, trimesh.Trimesh):
            log.info("skipped '%s': a %s, not triangles", node, type(geometry).__name__)
            continue
        rest = np.asarray(geometry.vertices, dtype=np.float64).reshape(-1, 3)
        faces = np.asarray(geometry.faces, dtype=np.int64).reshape(-1, 3)
        if len(faces) == 0:
            continue
        transform = np.asarray(transform, dtype=np.float64)
        if np.linalg.det(transform[:3, :3]) < 0:
            faces = faces[:, ::-1]  # a mirroring node flips the winding: keep front faces in front
        with np.errstate(invalid="ignore", over="ignore"):  # NaN/Inf vertices are judged later
            world = rest @ transform[:3, :3].T + transform[:3, 3]
        normals = None
        # trimesh keeps normals read from the file in its cache; asking for them
        # otherwise computes them from the unwelded vertices (creasing UV seams).
        if "vertex_normals" in geometry._cache.cache:
            file_normals = np.asarray(geometry.vertex_normals, dtype=np.float64).reshape(-1, 3)
            if file_normals.shape == rest.shape:
                # Normals transform by the inverse transpose of the linear part.
                normals = file_normals @ np.linalg.inv(transform[:3, :3])
        uvs = getattr(geometry.visual, "uv", None)
        if uvs is not None:
            uvs = np.asarray(uvs, dtype=np.float64)
            if uvs.shape != (len(rest), 2) or not np.isfinite(uvs).all():
                log.info("ignored the UVs of '%s': %s values for %d vertices", node, uvs.shape, len(rest))
                uvs = None
        albedo, texture, source = _material(geometry, str(node), uvs is not None, obj_materials, images)
        # Loaders copy a geometry per node: instances are recognised by content, not by name.
        key = (zlib.crc32(np.ascontiguousarray(rest).tobytes()), zlib.crc32(np.ascontiguousarray(faces).tobytes()),
               np.round(transform[:3, :3], 12).tobytes())
        objects.append(_Object(str(node), world, rest, faces, normals, uvs, albedo, texture, source, key))
    return objects


def srgb_to_linear(values: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 decoding of [0, 1] sRGB values."""
    values = np.asarray(values, dtype=np.float64)
    return np.where(values <= 0.04045, values / 12.92, ((values + 0.055) / 1.055) ** 2.4)


def _material(geometry, name: str, has_uvs: bool, obj_materials: dict | None = None, images: dict | None = None):
    """(per-vertex linear factor or None, sRGB texture or None, source) of one object.

    OBJ: its .mtl's Kd × map_Kd (see _obj_materials); glTF: baseColorFactor (linear) ×
    baseColorTexture (sRGB); vertex colours (8-bit, taken as sRGB, as PLY files mean them)."""
    visual = geometry.visual
    count = len(geometry.vertices)
    kind = getattr(visual, "kind", None)
    if kind in ("vertex", "face"):
        colours = np.asarray(visual.vertex_colors, dtype=np.float64).reshape(-1, 4)[:, :3] / 255.0
        if colours.shape == (count, 3):
            return srgb_to_linear(colours).astype(np.float32), None, "vertex"
        return None, None, "default"
    material = getattr(visual, "material", None)
    if obj_materials is not None:
        colour, texture = obj_materials.get(getattr(material, "name", None), (None, None))
    elif material is not None and type(material).__name__ == "PBRMaterial":
        factor = getattr(material, "baseColorFactor", None)
        colour = None if factor is None else np.asarray(factor, dtype=np.float64).reshape(-1)[:3] / 255.0
        image = getattr(material, "baseColorTexture", None)
        images = {} if images is None else images
        if image is not None and id(image) not in images:
            images[id(image)] = (image, np.ascontiguousarray(np.asarray(image.convert("RGBA"), dtype=np.uint8)))
        texture = None if image is None else images[id(image)][1]
        if texture is not None and texture.shape[0] * texture.shape[1] > MAX_TEXTURE_PIXELS:
            log.warning("warning: the texture of '%s' is over %d megapixels: not used", name,
                        MAX_TEXTURE_PIXELS // 1_000_000)
            texture = None
    else:
        colour, texture = None, None
    if texture is not None and not has_uvs:
        log.warning("warning: '%s' has a texture but no UVs: its material colour is used", name)
        texture = None
    if texture is not None:
        factor = colour if colour is not None else np.ones(3)
        return np.array(np.broadcast_to(factor, (count, 3)), dtype=np.float32), texture, "texture"
    if colour is not None:
        return np.array(np.broadcast_to(colour, (count, 3)), dtype=np.float32), None, "material"
    return None, None, "default"


def _assemble(path: Path, objects: list[_Object], crease_angle: float | None = None) -> Mesh:
    dropped = 0
    kept: list[_Object] = []
    for obj in objects:
        vertex_count = len(obj.world)
        bad = (obj.faces < 0) | (obj.faces >= vertex_count)
        if bad.any():
            index = int(obj.faces[bad][0])
            raise InputError(f"mesh '{path}': object '{obj.name}' has a face index {index} "
                             f"outside its {vertex_count} vertices")
        used = np.unique(obj.faces)
        finite = np.isfinite(obj.world[used]).all(axis=1)
        if not finite.all():
            raise InputError(f"mesh '{path}': {int((~finite).sum())} vertices used by faces are NaN or Inf "
                             f"(object '{obj.name}')")
        largest = float(np.abs(obj.world[used]).max(initial=0.0))
        if largest > MAX_COORDINATE:
            raise InputError(f"mesh '{path}': a vertex coordinate of {largest:.3g} (object '{obj.name}') is beyond "
                             f"the {MAX_COORDINATE:g} that float32 rendering can hold; rescale the mesh")
        good = _non_degenerate(obj.world, obj.faces)
        dropped += int((~good).sum())
        obj.faces = obj.faces[good]
        if len(obj.faces):
            kept.append(obj)
    if not kept:
        raise InputError(f"mesh '{path}': all {dropped} faces are degenerate (zero area)")
    if dropped:
        log.warning("dropped %d degenerate faces (zero area or repeated vertices) from '%s'", dropped, path)

    all_world = np.concatenate([o.world[np.unique(o.faces)] for o in kept])
    lo, hi = all_world.min(axis=0), all_world.max(axis=0)
    has_uvs = all(o.uvs is not None for o in kept)
    if has_uvs:
        uv_source = "mesh"
    else:
        uv_source, planar = _planar_mapping(lo, hi)
        log.info("'%s' has no UVs on every object: generated the '%s' mapping", path, uv_source)

    positions, rest, normals, uvs, ids, faces, albedo = [], [], [], [], [], [], []
    shared_normals: dict = {}
    textures, object_texture, object_faces = [], [], []
    offset = face_offset = 0
    for index, obj in enumerate(kept, start=1):
        uv = obj.uvs if has_uvs else planar(obj.world)
        n = obj.normals
        if n is not None and _usable_normals(n, obj.faces):
            n = n / np.linalg.norm(n, axis=1, keepdims=True).clip(1e-30)
        elif crease_angle is None:
            key = None if obj.instance_key is None else (obj.instance_key, obj.faces.shape)
            if key is None or key not in shared_normals:
                n = _smooth_normals(obj.world, obj.faces)
                if key is not None:
                    shared_normals[key] = n  # a translation moves no normal
            else:
                n = shared_normals[key]
        else:
            # Normals per face corner, then vertices split where their corners disagree.
            corners = obj.faces.ravel()
            rows = np.concatenate([obj.world[corners], obj.rest[corners],
                                   _crease_normals(obj.world, obj.faces, crease_angle), uv[corners]], axis=1)
            colour = obj.albedo if obj.albedo is not None else np.full((len(obj.world), 3), DEFAULT_ALBEDO)
            rows = np.concatenate([rows, colour[corners]], axis=1)
            unique, inverse = np.unique(rows, axis=0, return_inverse=True)
            obj.world, obj.rest, n, uv = unique[:, :3], unique[:, 3:6], unique[:, 6:9], unique[:, 9:11]
            obj.albedo = unique[:, 11:14]
            obj.faces = inverse.reshape(-1, 3)
        n = _unit_everywhere(n, obj.world, obj.faces)
        positions.append(obj.world)
        rest.append(obj.rest)
        normals.append(n)
        uvs.append(uv)
        ids.append(np.full(len(obj.world), index, dtype=np.float64))
        albedo.append(obj.albedo if obj.albedo is not None else np.full((len(obj.world), 3), DEFAULT_ALBEDO))
        # One entry per distinct texture: instances point at the same one (uploaded once).
        slot = next((i for i, known in enumerate(textures) if known is obj.texture), None)
        if obj.texture is not None and slot is None:
            textures.append(obj.texture)
            slot = len(textures) - 1
        object_texture.append(-1 if obj.texture is None else slot)
        faces.append(obj.faces + offset)
        object_faces.append((face_offset, len(obj.faces)))
        offset += len(obj.world)
        face_offset += len(obj.faces)

    as32 = lambda parts: np.ascontiguousarray(np.concatenate(parts), dtype=np.float32)  # noqa: E731
    return Mesh(
        positions=as32(positions),
        rest=as32(rest),
        normals=as32(normals),
        uvs=as32(uvs),
        object_id=as32(ids),
        faces=np.ascontiguousarray(np.concatenate(faces), dtype=np.uint32),
        uv_source=uv_source,
        name=path.stem,
        object_names=[o.name for o in kept],
        dropped_faces=dropped,
        albedo=as32(albedo),
        textures=textures,
        object_texture=object_texture,
        object_faces=object_faces,
        albedo_source=max((o.albedo_source for o in kept), key=_SOURCE_RANK.index),
    )


def _non_degenerate(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Mask of faces with three distinct indices and an area above float32 noise."""
    distinct = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    cross = np.linalg.norm(np.cross(b - a, c - a), axis=1)
    # |(b−a)×(c−a)| = 2·area; relative to the longest edge² it is 2·sin of the smallest angle-ish.
    longest = np.maximum.reduce([((b - a) ** 2).sum(1), ((c - b) ** 2).sum(1), ((a - c) ** 2).sum(1)])
    return distinct & (cross > 1e-12 * longest) & (longest > 0)


def _unit_everywhere(normals: np.ndarray, vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Vertex normals that cancelled out (opposite faces around a vertex) take the normal of
    one face they belong to, so the shader never interpolates from a zero normal."""
    length = np.linalg.norm(normals, axis=1)
    zero = ~(length > 1e-8)
    if not zero.any():
        return normals
    normals = normals.copy()
    face_normals = _unit_face_normals(vertices[faces])
    owner = np.zeros(len(vertices), dtype=np.int64)
    owner[faces.ravel()] = np.repeat(np.arange(len(faces)), 3)
    normals[zero] = face_normals[owner[zero]]
    return normals


def _usable_normals(normals: np.ndarray, faces: np.ndarray) -> bool:
    used = normals[np.unique(faces)]
    length = np.linalg.norm(used, axis=1)
    return bool(np.isfinite(used).all() and (length > 1e-8).all())


def _unit_face_normals(tri: np.ndarray) -> np.ndarray:
    """(F, 3) unit normals of triangles (F, 3, 3), from their winding."""
    normals = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    return normals / np.linalg.norm(normals, axis=1, keepdims=True).clip(1e-300)


def _welded(vertices: np.ndarray, faces: np.ndarray):
    """Positions welded (UV seams split vertices that should share a normal), with the
    welded faces' unit normals and corner angles: (inverse, welded_faces, face_normals, angles)."""
    import trimesh

    unique, inverse = np.unique(vertices, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    welded_faces = inverse[faces]
    tri = unique[welded_faces]
    return inverse, welded_faces, _unit_face_normals(tri), trimesh.triangles.angles(tri)


def _smooth_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Angle-weighted vertex normals: n_v = normalize(Σ_f angle_f(v) · n_f), over welded
    positions so that UV seams do not show as creases."""
    import trimesh

    inverse, welded_faces, face_normals, angles = _welded(vertices, faces)
    welded = trimesh.geometry.weighted_vertex_normals(
        vertex_count=int(inverse.max()) + 1, faces=welded_faces, face_normals=face_normals, face_angles=angles)
    return np.asarray(welded, dtype=np.float64)[inverse]


def _crease_normals(vertices: np.ndarray, faces: np.ndarray, crease_angle: float) -> np.ndarray:
    """(3F, 3) normals per face corner: at corner (f, v),
    n = normalize(Σ angle_g(v) · n_g) over the faces g around v with n_f · n_g ≥ cos(crease_angle),
    so smooth regions are smooth and creases sharper than the angle stay sharp.
    Positions are welded first, as for smooth normals.
    """
    _, welded, face_normals, angles = _welded(vertices, faces)
    angles = angles.reshape(-1)  # per corner
    corner_vertex = welded.reshape(-1)
    corner_face = np.repeat(np.arange(len(faces)), 3)
    # Every pair of corners around the same vertex: group the corners by vertex.
    order = np.argsort(corner_vertex, kind="stable")
    sorted_vertex = corner_vertex[order]
    starts = np.flatnonzero(np.r_[True, sorted_vertex[1:] != sorted_vertex[:-1]])
    counts = np.diff(np.r_[starts, len(order)])
    group = np.repeat(np.arange(len(starts)), counts)  # of each sorted corner
    pairs = counts[group]  # a corner pairs with every corner of its group
    if int(pairs.sum()) > MAX_CREASE_PAIRS:
        raise InputError(f"--crease-angle compares every pair of faces around a vertex; this mesh has a vertex "
                         f"shared by {int(counts.max())} faces ({int(pairs.sum()):,} pairs, over "
                         f"{MAX_CREASE_PAIRS:,}): leave --crease-angle out or supply normals in the file")
    first = np.repeat(np.arange(len(order)), pairs)
    within = np.arange(len(first)) - np.repeat(np.cumsum(pairs) - pairs, pairs)
    second = starts[group[first]] + within
    a, b = order[first], order[second]  # corner indices
    close = np.einsum("ij,ij->i", face_normals[corner_face[a]], face_normals[corner_face[b]]) \
        >= np.cos(np.radians(crease_angle)) - 1e-9
    sums = np.zeros((len(corner_vertex), 3))
    np.add.at(sums, a[close], face_normals[corner_face[b[close]]] * angles[b[close], None])
    return sums / np.linalg.norm(sums, axis=1, keepdims=True).clip(1e-300)


def _planar_mapping(lo: np.ndarray, hi: np.ndarray):
    """The generated UV mapping `planar_<uv axes>`.

    An orthographic projection along the bounding box's shortest axis:
    u = (p_a − lo_a) / s, v = (p_b − lo_b) / s, where a is the longest axis, b the
    second and s the longest extent, so texels are square and UVs lie in [0, 1].
    Seam-free and smooth; surfaces parallel to the projection axis get stretched.
    """
    extent = hi - lo
    order = np.argsort(-extent, kind="stable")
    a, b = int(order[0]), int(order[1])
    scale = float(extent[a]) if extent[a] > 0 else 1.0

    def planar(world: np.ndarray) -> np.ndarray:
        return np.stack([(world[:, a] - lo[a]) / scale, (world[:, b] - lo[b]) / scale], axis=1)

    return f"planar_{_AXES[a]}{_AXES[b]}", planar
