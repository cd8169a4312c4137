"""Render the README's pictures of the shipped example design: docs/example.gif and docs/example_page.png.

    python examples/make_example_design.py && python examples/render_example.py

The GIF is `ocon show --out` (matplotlib through Pillow); the PNG is the interactive HTML page as headless
Chromium draws it offline (ocon_viz.browser, the viewer test's own check).
"""

import tempfile
from pathlib import Path

from ocon_env import design_file
from ocon_viz import browser
from ocon_viz.html import write_html
from ocon_viz.render import write_animation

root = Path(__file__).resolve().parents[1]
contents = design_file.read(root / "examples" / "example_design.json")
docs = root / "docs"
write_animation(contents, docs / "example.gif", n_frames=30, fps=10, size=5.0, dpi=72)
with tempfile.TemporaryDirectory() as tmp:
    page = write_html(contents, Path(tmp) / "example.html")
    load = browser.screenshot(page, docs / "example_page.png")
if load.errors or load.remote_requests:
    raise SystemExit(f"the page logged errors {load.errors} or asked the network for {load.remote_requests}")
print(f"wrote {docs / 'example.gif'} and {docs / 'example_page.png'}")
