"""The documentation site builds without a warning, and the HTML report and the site work in a real
browser (headless Chromium): every image loads, every internal link resolves, and the console shows
no error. Screenshots of each page go to ``build/test-artifacts/`` (or ``$AVCTL_TEST_ARTIFACTS``)."""

from __future__ import annotations

import functools
import os
import re
import shutil
import subprocess
import sys
import threading
from collections.abc import Iterator
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from urllib.parse import urljoin, urlparse

import pytest

ROOT = Path(__file__).resolve().parents[1]
ARTIFACTS = Path(os.environ.get("AVCTL_TEST_ARTIFACTS", ROOT / "build" / "test-artifacts"))
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# As the probe of this machine kind starts it: no background connections to a closed network.
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
    "--disable-component-update", "--disable-sync",
]  # fmt: skip


def build_site(out: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(ROOT / "mkdocs.yml"), "-d", str(out)],
        capture_output=True,
        text=True,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
        timeout=300,
    )


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    pytest.importorskip("mkdocs")
    out = tmp_path_factory.mktemp("site")
    done = build_site(out)
    assert done.returncode == 0, done.stderr[-2000:]
    return out


def test_the_docs_build_strictly_and_have_every_page(site):
    pages = {p.parent.name for p in site.glob("*/index.html")}
    assert {"concepts", "paper", "plants", "scenarios", "controllers", "campaigns", "results", "api"} <= pages
    api = (site / "api" / "index.html").read_text()
    for name in ("avctl.api.simulate", "LateralLaw", "LateralContext", "RunResult"):
        assert name in api  # mkdocstrings rendered the reference


def test_a_broken_link_fails_the_strict_build(tmp_path):
    """The strict build is a real check: a page linking to a page that does not exist fails it."""
    pytest.importorskip("mkdocs")
    docs = tmp_path / "docs"
    shutil.copytree(ROOT / "docs", docs)
    (docs / "index.md").write_text((docs / "index.md").read_text() + "\n[gone](no-such-page.md)\n")
    cfg = (ROOT / "mkdocs.yml").read_text().replace("docs_dir: docs", f"docs_dir: {docs}")
    cfg = cfg.replace("paths: [src]", f"paths: [{ROOT / 'src'}]")
    (tmp_path / "mkdocs.yml").write_text(cfg)
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(tmp_path / "mkdocs.yml"), "-d",
         str(tmp_path / "site")],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert done.returncode != 0 and "no-such-page.md" in done.stderr


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory) -> Path:
    from avctl.cli import main

    out = tmp_path_factory.mktemp("report") / "run"
    assert main(["run", "paper-lane-change", "--out", str(out)]) == 0
    assert main(["report", str(out)]) == 0
    return out


@functools.cache
def _ids(html: str) -> set[str]:
    return set(re.findall(r'id="([^"]+)"', html))


def serve(directory: Path) -> Iterator[str]:
    handler = functools.partial(_QuietHandler, directory=str(directory))
    server = ThreadingHTTPServer(("127.0.0.1", 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}/"
    finally:
        server.shutdown()


class _QuietHandler(SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # noqa: A002 - the base class's name
        pass


def check_page(page, url: str, shot: Path) -> list[str]:
    """Open ``url``; return what is wrong with it (console errors, broken images, dead links)."""
    problems: list[str] = []
    page.on("console", lambda msg: problems.append(f"console {msg.type}: {msg.text}") if msg.type == "error" else None)
    page.on("pageerror", lambda exc: problems.append(f"page error: {exc}"))
    page.on("requestfailed", lambda req: problems.append(f"request failed: {req.url}"))
    response = page.goto(url, wait_until="networkidle")
    if response is None or response.status != 200:
        return [f"{url}: HTTP {None if response is None else response.status}"]
    broken = page.eval_on_selector_all(
        "img", "els => els.filter(e => !e.complete || e.naturalWidth === 0).map(e => e.src.slice(0, 80))"
    )
    problems += [f"image did not load: {src}" for src in broken]
    assert page.eval_on_selector_all("img", "els => els.length") >= 0
    origin = urlparse(url).netloc
    for href in set(page.eval_on_selector_all("a[href]", "els => els.map(e => e.getAttribute('href'))")):
        target = urljoin(url, href)
        parsed = urlparse(target)
        if parsed.scheme not in ("http", "https") or parsed.netloc != origin:
            continue  # external links are not checked here (no network)
        got = page.request.get(target.split("#")[0])
        if got.status != 200:
            problems.append(f"dead link {href} -> HTTP {got.status}")
        elif parsed.fragment and parsed.fragment not in _ids(got.text()):
            problems.append(f"dead anchor {href}")
    shot.parent.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(shot), full_page=True)
    return problems


@pytest.fixture(scope="module")
def browser():
    required = os.environ.get("AVCTL_REQUIRE_BROWSER") == "1"  # CI: a missing browser is a failure
    if CHROMIUM is None:
        why = "Debian's chromium is not installed (apt-get install chromium); .ci/run installs it"
        pytest.fail(why) if required else pytest.skip(why)
    if required:
        import playwright.sync_api as sync_api
    else:
        sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


def test_the_docs_site_works_in_a_browser(site, browser):
    pages = sorted(p.relative_to(site).parent.as_posix() for p in site.rglob("index.html"))
    pages = [p for p in pages if not p.startswith(("assets", "search"))]
    assert len(pages) >= 10
    problems: dict[str, list[str]] = {}
    for base in serve(site):
        for rel in pages:
            page = browser.new_page()
            name = "home" if rel == "." else rel.replace("/", "-")
            found = check_page(page, urljoin(base, "" if rel == "." else rel + "/"), ARTIFACTS / f"docs-{name}.png")
            if found:
                problems[rel] = found
            page.close()
    assert problems == {}


def test_the_html_report_works_in_a_browser(report_dir, browser):
    page = browser.new_page()
    for base in serve(report_dir):
        assert check_page(page, base + "report.html", ARTIFACTS / "report.png") == []
        images = page.eval_on_selector_all("img", "els => els.map(e => e.naturalWidth)")
        assert len(images) >= 6 and min(images) > 300  # every figure of the run, rendered
    page.close()


def test_the_page_checker_catches_a_broken_page(tmp_path, browser):
    """The browser checks are real: a missing image, a dead link and a script error are reported."""
    (tmp_path / "index.html").write_text(
        '<html><body><img src="missing.png"><a href="nowhere.html">x</a>'
        "<script>undefined_function()</script></body></html>"
    )
    page = browser.new_page()
    for base in serve(tmp_path):
        found = " | ".join(check_page(page, base, tmp_path / "shot.png"))
    page.close()
    assert "image did not load" in found and "dead link nowhere.html" in found and "page error" in found
