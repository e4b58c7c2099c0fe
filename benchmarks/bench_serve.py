"""`npr-post serve`: slider event → preview on screen, measured in the page, at 960×540.

    python benchmarks/bench_serve.py [--size 960x540] [--moves 30] [--pipeline comic] [--param toon.ambient]

Starts `npr-post serve spot` in a child process, opens its page in the system's headless
Chromium (Playwright), and moves one slider by one step at a time with the keyboard. The page
times each change from the input event's timestamp to the preview image being decoded
(`performance.now()`, app.js's `window.__npr.latencies`); the server's own time per preview
(the GL thread: passes, read-back, PNG) comes back in each image's header.

`step`: wait for each move's preview before the next (the latency of one change).
`drag`: 60 moves a second without waiting, as a hand drags; the server renders only the latest
setting, so fewer previews than moves come back; the latency is of those shown.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="960x540")
    parser.add_argument("--moves", type=int, default=30)
    parser.add_argument("--pipeline", default="comic")
    parser.add_argument("--param", default="toon.ambient", help="the slider moved (node.param)")
    parser.add_argument("--samples", default=None, help="serve's --samples (default: stylize's)")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    command = [sys.executable, "-m", "npr_post", "serve", "spot", "-p", args.pipeline, "--size", args.size,
               "--port", "0"] + (["--samples", args.samples] if args.samples else [])
    server = subprocess.Popen(command, stdout=subprocess.PIPE, text=True)
    try:
        url = server.stdout.readline().split()[1]
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1400, "height": 800})
            page.goto(url)
            page.wait_for_function("() => window.__npr.fullShown > 0", timeout=60000)
            slider = page.locator(f'[data-key="{args.param}"] input[type=range]')
            slider.focus()
            for _ in range(5):  # warm-up: the first previews compile the preview's programs
                page.keyboard.press("ArrowRight")
                page.wait_for_function("() => window.__npr.previewShown === window.__npr.lastRequest")
            page.evaluate("() => { window.__npr.latencies = []; window.__npr.renderMs = []; }")
            for k in range(args.moves):
                page.keyboard.press("ArrowRight" if k % 20 < 10 else "ArrowLeft")
                page.wait_for_function("() => window.__npr.previewShown === window.__npr.lastRequest")
            step = page.evaluate("() => ({latencies: window.__npr.latencies, render: window.__npr.renderMs})")
            page.wait_for_function("() => window.__npr.fullShown === window.__npr.lastRequest", timeout=60000)
            page.evaluate("() => { window.__npr.latencies = []; window.__npr.renderMs = []; }")
            for k in range(args.moves):
                page.keyboard.press("ArrowRight" if k % 20 < 10 else "ArrowLeft")
                time.sleep(1 / 60)
            page.wait_for_function("() => window.__npr.previewShown === window.__npr.lastRequest", timeout=60000)
            drag = page.evaluate("() => ({latencies: window.__npr.latencies, render: window.__npr.renderMs})")
            page.wait_for_function("() => window.__npr.fullShown === window.__npr.lastRequest", timeout=60000)
            full = page.evaluate("() => window.__npr.lastShown")
            page.screenshot(path=str(Path("/tmp/bench_serve.png")))
            browser.close()
    finally:
        server.terminate()
        server.wait(timeout=30)
    print(f"serve spot -p {args.pipeline} --size {args.size}: moving {args.param}")
    for name, result in (("step", step), ("drag", drag)):
        latencies, render = result["latencies"], result["render"]
        q = statistics.quantiles(latencies, n=4) if len(latencies) > 1 else latencies * 3
        print(f"  {name}: {len(latencies)} previews for {args.moves} moves; event -> preview shown "
              f"median {statistics.median(latencies):.1f} ms (IQR {q[0]:.1f}-{q[2]:.1f}); server per preview "
              f"median {statistics.median(render):.1f} ms")
    print(f"  the full image after the last move: {full['width']}x{full['height']}, {full['render_ms']:.1f} ms "
          "on the server")


if __name__ == "__main__":
    main()
