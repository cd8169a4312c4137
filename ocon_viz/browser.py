"""Load a page in headless Chromium with the network off and take a screenshot (the viewer's own check).

Drives Debian's Chromium (``chromium`` on PATH) through playwright (the dev extra), no browser download.
WebGL (plotly's ``scatter3d``) needs SwiftShader in headless mode: ``--enable-unsafe-swiftshader``.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

FLAGS = (
    "--no-sandbox",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
    "--no-first-run",
    "--disable-background-networking",  # this machine's closed network refuses Chromium's background calls
    "--disable-component-update",
    "--disable-sync",
)


@dataclass
class PageLoad:
    screenshot: Path
    messages: list = field(default_factory=list)  # (type, text) of console messages and page errors
    requests: list = field(default_factory=list)  # every URL the page asked for

    @property
    def errors(self) -> list:
        return [m for m in self.messages if m[0] == "error"]

    @property
    def remote_requests(self) -> list:
        return [u for u in self.requests if not u.startswith("file:")]


def chromium() -> str | None:
    """Path of a Chromium executable, or None."""
    return shutil.which("chromium") or shutil.which("chromium-browser")


def screenshot(page: Path, out: Path, width: int = 1000, height: int = 800, settle_ms: int = 1000) -> PageLoad:
    """Open ``page`` (a local file) offline, wait for plotly's canvas, screenshot to ``out``."""
    from playwright.sync_api import sync_playwright

    browser = chromium()
    if browser is None:
        raise ValueError("no Chromium on PATH: install Debian's package 'chromium'")
    load = PageLoad(screenshot=Path(out))
    with sync_playwright() as pw:
        chrome = pw.chromium.launch(executable_path=browser, args=list(FLAGS))
        try:
            tab = chrome.new_context(viewport={"width": width, "height": height}, offline=True).new_page()
            tab.on("console", lambda m: load.messages.append((m.type, m.text)))
            tab.on("pageerror", lambda e: load.messages.append(("error", str(e))))
            tab.on("request", lambda r: load.requests.append(r.url))
            tab.goto(Path(page).resolve().as_uri())
            tab.wait_for_selector(".js-plotly-plot canvas", timeout=60_000)
            tab.wait_for_timeout(settle_ms)  # WebGL draws on the next frames
            tab.screenshot(path=str(out))
        finally:
            chrome.close()
    return load
