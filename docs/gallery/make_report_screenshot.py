"""Regenerate ``docs/gallery/report.png``: the top of the demo's report.html in headless Chromium.

    python docs/gallery/make_report_screenshot.py

Runs ``flowportrait demo`` (seed 0, 300 frames) in a temporary folder, writes
its report, screenshots it with Debian's ``chromium`` (``apt-get install
chromium``) and keeps the top of the page as a palette PNG under 250 kB.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

HERE = Path(__file__).resolve().parent
WIDTH, HEIGHT, CROP = 1100, 2400, 1560
MAX_BYTES = 250_000


def main() -> None:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        sys.exit("chromium is not installed (apt-get install chromium)")
    from flowportrait.cli._demo import run_demo
    from flowportrait.report import write_report

    with tempfile.TemporaryDirectory() as d:
        out = Path(d) / "flowportrait-demo"
        run_demo(out, seed=0, progress=False, echo=lambda *_: None)
        page = write_report(out)
        shot = Path(d) / "shot.png"
        subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                        f"--user-data-dir={Path(d) / 'profile'}", f"--window-size={WIDTH},{HEIGHT}",
                        f"--screenshot={shot}", page.as_uri()], check=True, capture_output=True, timeout=120)
        img = np.asarray(Image.open(shot).convert("RGB"))[:CROP]
    im = Image.fromarray(img)
    for n in (256, 128, 64, 32):
        q = im.quantize(colors=n, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
        path = HERE / "report.png"
        q.save(path, optimize=True)
        if path.stat().st_size <= MAX_BYTES:
            break
    print(f"{path}: {img.shape[1]}x{img.shape[0]}, {path.stat().st_size / 1e3:.0f} kB, {n} colours")


if __name__ == "__main__":
    main()
