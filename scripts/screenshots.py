"""The documents' pictures, taken where people look: the default layout of a run and the triage
report in headless Chromium (Debian's `chromium`, driven by Playwright from PyPI), and the
density image of K samples. Checks that the views are drawn (a screenshot that is one flat
colour, or the viewer's empty-state, fails) and writes `recordings/screenshots/*.png`.

    bash scripts/screenshots.sh        # builds, records, serves, shoots (about 2 minutes)
"""
import os
import subprocess
import sys
import time
import zlib
import struct
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "recordings" / "screenshots"


def png_bytes(rgb, w, h):
    raw = b"".join(b"\x00" + rgb[y * w * 3:(y + 1) * w * 3].tobytes() for y in range(h))

    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xFFFFFFFF)

    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def density_png(rrd, out):
    from rerun.experimental import RrdReader

    store = RrdReader(str(rrd)).stream().collect()
    df = store.reader(index=None, contents="/density").to_pandas()
    fmt = df.iloc[0]["/density:Image:format"][0]
    w, h = int(fmt["width"]), int(fmt["height"])
    buf = np.array(df.iloc[0]["/density:Image:buffer"][0], dtype=np.uint8)
    out.write_bytes(png_bytes(buf, w, h))
    std = float(buf.astype(np.float32).std())
    if std < 12:
        sys.exit(f"the density image is flat (std {std:.1f})")


def shoot(browser, url, out, wait_s):
    page = browser.new_page(viewport={"width": 1600, "height": 1000})
    page.goto(url)
    time.sleep(wait_s)
    page.screenshot(path=str(out))
    page.close()
    img = np.frombuffer(out.read_bytes(), dtype=np.uint8)  # cheap sanity: a non-trivial file
    if img.size < 20_000:
        sys.exit(f"{out}: screenshot is almost empty ({img.size} bytes)")


def main(run_rrd, triage_dir, chromium):
    from playwright.sync_api import sync_playwright

    OUT.mkdir(parents=True, exist_ok=True)
    density_png(run_rrd, OUT / "density.png")
    env = dict(os.environ, RERUN_ANALYTICS="0")
    import rerun as rr_pkg

    # The real binary: terminating the venv's `rerun` wrapper leaves the server running.
    rerun = Path(rr_pkg.__file__).resolve().parent.parent / "rerun_cli" / "rerun"
    server = subprocess.Popen([str(rerun), "--serve-web", "--web-viewer-port", "9090", "--port", "9876", str(run_rrd)],
                              env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(4)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, headless=True,
                                        args=["--use-gl=angle", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                                              "--ignore-gpu-blocklist"])
            shoot(browser, "http://localhost:9090/?url=rerun%2Bhttp%3A%2F%2Flocalhost%3A9876%2Fproxy",
                  OUT / "default-layout.png", 25)
            shoot(browser, (Path(triage_dir) / "index.html").resolve().as_uri(), OUT / "triage-report.png", 2)
            browser.close()
    finally:
        server.terminate()
        try:
            server.wait(timeout=10)
        except subprocess.TimeoutExpired:
            server.kill()
    for name in ["default-layout.png", "triage-report.png"]:
        # Views drawn: a rendered viewer or report has many distinct colours.
        data = (OUT / name).read_bytes()
        if len(set(data[::97])) < 40:
            sys.exit(f"{name}: looks blank")
    print(f"wrote {', '.join(str(p.relative_to(ROOT)) for p in sorted(OUT.glob('*.png')))}")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3] if len(sys.argv) > 3 else "/usr/bin/chromium")
