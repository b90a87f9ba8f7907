#!/usr/bin/python3
"""report.html is one self-contained page that embeds its pictures.

    /usr/bin/python3 tests/python/check_report.py target/release/kerrain [pipelines/ci.toml]

Runs the job (which has a check) into a temporary directory, then parses report.html with
Python's html.parser:
- no remote resource: no <script>, <link>, <iframe>, <object> or <embed>; every src and
  href a data: URI; no URL in the text but the SVG namespace;
- the two <img> are data:image/png;base64 URIs whose bytes are elevation.png and
  variance.png of the same set;
- inline SVG plots: two tile grids, the calibration plot, the error histogram and error
  vs distance (with their colour bars, 8 <svg> elements);
- the key figures name report.json's rmse and grid.
If Debian's chromium is installed (scripts/test.sh installs it), it renders the page
headless to a PNG, read with GDAL: it must not be blank (many colours, much non-white).
"""
import base64
import html.parser
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile

import numpy as np
from osgeo import gdal

gdal.UseExceptions()


class Page(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.tags = []
        self.images = []
        self.links = []

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        a = dict(attrs)
        for key in ("src", "href"):
            if key in a:
                self.links.append(a[key])
        if tag == "img":
            self.images.append(a.get("src", ""))


def main():
    kerrain = os.path.abspath(sys.argv[1])
    job = sys.argv[2] if len(sys.argv) > 2 else "pipelines/ci.toml"
    failures = []
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([kerrain, "run", job, "--out", tmp], check=True, stderr=subprocess.DEVNULL)
        text = open(os.path.join(tmp, "report.html"), encoding="utf-8").read()
        report = json.load(open(os.path.join(tmp, "report.json")))
        page = Page()
        page.feed(text)
        urls = set(re.findall(r"[a-z]+://[^\s\"'<>)]*", text))
        pngs = [open(os.path.join(tmp, n), "rb").read() for n in ("elevation.png", "variance.png")]
        prefix = "data:image/png;base64,"
        embedded = [base64.b64decode(s[len(prefix):]) for s in page.images if s.startswith(prefix)]
        checks = {
            "no scripts, links, frames or objects": not set(page.tags) & {"script", "link", "iframe", "object", "embed"},
            "every src/href a data: URI": all(l.startswith("data:") for l in page.links),
            "no URL but the SVG namespace": urls <= {"http://www.w3.org/2000/svg"},
            "the two previews embedded byte for byte": embedded == pngs,
            "8 inline SVG (tiles, calibration, histogram, error vs distance, colour bars)": page.tags.count("svg") == 8,
            "key figures": ("%.4g" % report["check"]["rmse"]) in text and "%d x %d cells" % (report["grid"]["cols"], report["grid"]["rows"]) in text,
        }
        chromium = shutil.which("chromium")
        if chromium:
            shot = os.path.join(tmp, "page.png")
            subprocess.run([chromium, "--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars",
                            "--window-size=1200,2600", "--screenshot=" + shot, "file://" + os.path.join(tmp, "report.html")],
                           check=True, capture_output=True, timeout=180)
            ds = gdal.Open(shot)
            rgb = np.stack([ds.GetRasterBand(b + 1).ReadAsArray() for b in range(3)], axis=-1).reshape(-1, 3)
            colours = len(np.unique(rgb[:, 0].astype(np.int64) * 65536 + rgb[:, 1].astype(np.int64) * 256 + rgb[:, 2]))
            ink = float(np.mean(np.any(rgb < 240, axis=1)))
            print("chromium screenshot: %d x %d, %d colours, %.1f %% non-white" % (ds.RasterXSize, ds.RasterYSize, colours, 100 * ink))
            checks["rendered by chromium, not blank"] = colours > 50 and ink > 0.05
        else:
            print("chromium not installed: the page is not rendered")
        print("report.html: %d bytes; %s" % (len(text), ", ".join("%s %s" % (k, "ok" if v else "FAIL") for k, v in checks.items())))
        failures += [k for k, v in checks.items() if not v]
    if failures:
        print("\n".join(["FAIL"] + failures))
        sys.exit(1)
    print("OK: report.html is self-contained and embeds its pictures")


if __name__ == "__main__":
    main()
