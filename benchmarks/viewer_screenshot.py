"""The README's viewer screenshot: a run's viewer.html in headless Chromium at a chosen moment.

Run:  python benchmarks/viewer_screenshot.py RUN_DIR --time 60 --out docs/viewer-show16k.png
      [--azimuth -1.0 --elevation 0.35]

Writes RUN_DIR/viewer.html (swarmshape view), opens it in Debian's chromium through Playwright,
seeks the frame nearest ``--time`` and saves the page as a PNG.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np

from swarmshape.viz.viewer import write_viewer


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--time", type=float, default=0.0, help="s into the run")
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args(argv)
    from playwright.sync_api import sync_playwright

    page_path = write_viewer(args.run_dir)
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=shutil.which("chromium"),
                                             args=["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"])
        page = browser.new_page(viewport={"width": 1280, "height": 760})
        page.goto(page_path.resolve().as_uri())
        page.wait_for_function("document.body.dataset.ready === 'true'", timeout=300_000)
        times = np.array(page.evaluate("swarmshapeViewer.times"))
        frame = int(np.argmin(np.abs(times - args.time)))
        page.evaluate(f"swarmshapeViewer.seek({frame})")
        page.wait_for_timeout(300)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(args.out))
        browser.close()
    print(f"wrote {args.out} (frame {frame}, t = {times[frame]:.1f} s)")


if __name__ == "__main__":
    main()
