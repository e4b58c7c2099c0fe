"""What the benchmark scripts share: timing with medians and spreads, and spot on the GPU."""

from __future__ import annotations

import compileall
import os
import statistics
import time
from pathlib import Path

# One BLAS thread, as the npr-post command sets it (npr_post/cli.py: OpenBLAS's spinning threads
# slow llvmpipe's next pass): the in-process benchmarks time what the command runs. Set before
# numpy loads, so import this module first.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def byte_compile_npr_post() -> None:
    """Byte-compile npr_post, as `pip install` does, before timing processes: with
    PYTHONDONTWRITEBYTECODE set (this machine sets it) every process of an editable checkout
    would compile its ~70 modules from source (about 100 ms), which installed packages never do."""
    import npr_post

    compileall.compile_dir(str(Path(npr_post.__file__).parent), quiet=1)


def timed(function, runs: int, warmup: int = 3) -> list[float]:
    for _ in range(warmup):
        function()
    samples = []
    for _ in range(runs):
        start = time.perf_counter()
        function()
        samples.append((time.perf_counter() - start) * 1e3)
    return samples


def timed_pair(first, second, runs: int, warmup: int = 3) -> tuple[list[float], list[float]]:
    """Alternate two functions run by run, so that drift on a shared machine hits both alike."""
    for _ in range(warmup):
        first()
        second()
    a, b = [], []
    for _ in range(runs):
        for function, samples in ((first, a), (second, b)):
            start = time.perf_counter()
            function()
            samples.append((time.perf_counter() - start) * 1e3)
    return a, b


def summary(samples: list[float]) -> str:
    q1, _, q3 = statistics.quantiles(samples, n=4)
    return f"{statistics.median(samples):7.1f} ms (IQR {q1:.1f}-{q3:.1f})"


def parse_size(text: str) -> tuple[int, int]:
    width, height = (int(v) for v in text.lower().split("x"))
    return width, height


def spot_on_gpu(size: tuple[int, int], silhouette_width: str | None):
    """(context, Stylizer, GPU G-buffer) of the bundled mesh seen from its front."""
    import npr_post
    from npr_post.gpu.context import describe
    from npr_post.gpu.stylizer import Stylizer

    stylizer = Stylizer()
    ctx = stylizer.ctx
    print(describe(ctx))
    mesh = npr_post.load_mesh("spot")
    camera = npr_post.orbit_camera(*mesh.bounding_sphere(), size=size, azimuth=215)
    gpu = stylizer.render(mesh, camera, silhouette_width=silhouette_width)
    ctx.finish()
    return ctx, stylizer, gpu, mesh, camera
