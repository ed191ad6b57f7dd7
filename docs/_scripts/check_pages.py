"""Load every page of the built site in headless Chromium and report what a reader would find broken.

Run after the build (``python -m sphinx -W -b html docs docs/_build/html``)::

    python docs/_scripts/check_pages.py                    # every page of docs/_build/html; exit 1 on a problem
    python docs/_scripts/check_pages.py --json report.json # and the measurements, page by page

Each page is loaded at 1400 x 1000 px (a laptop's window) from ``file://``, so a page that needs a server or the
network shows here as it would offline. Per page it measures:

* the page's height (px);
* every table wider than its room: the table's content wider than its scroll container (``scrollWidth >
  clientWidth``: the reader scrolls sideways to see its last columns) or the table itself wider than the article
  column;
* every image that did not load (``naturalWidth == 0``);
* every script error: an uncaught exception, a ``console.error`` and a resource the browser failed to load;
* every MathJax error (an ``mjx-merror`` element: a formula MathJax could not typeset).

Chromium is driven over the Chrome DevTools Protocol (``--remote-debugging-port``) with the ``websockets``
package's synchronous client (the ``docs`` extra); no browser download, no network.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request

DOCS = pathlib.Path(__file__).resolve().parent.parent
BUILD = DOCS / "_build" / "html"
WIDTH, HEIGHT = 1400, 1000
# The folders of the build that hold no page a reader opens from the site's navigation: the highlighted sources
# of viewcode (hundreds of code listings) and the build's own assets.
SKIP_DIRS = {"_modules", "_sources", "_static", "_images", "_downloads"}
# Sphinx's own index pages, whose dotted names have no break points: custom.css lets them break anywhere.
BREAK_ANYWHERE = {"genindex.html", "py-modindex.html"}
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")

# What the page reports once it has loaded; MathJax typesets after the load event, so the script waits for it.
MEASURE = r"""
(async () => {
  if (window.MathJax && MathJax.startup && MathJax.startup.promise) {
    try { await MathJax.startup.promise; } catch (e) {}
  }
  const article = document.querySelector('article[role="main"]') || document.body;
  const style = getComputedStyle(article);
  const column = article.clientWidth - parseFloat(style.paddingLeft) - parseFloat(style.paddingRight);
  const tables = [];
  document.querySelectorAll('article table').forEach((table, index) => {
    // A table scrolls itself (custom.css: display block) or inside its own wrapper (furo's div.table-wrapper);
    // any other parent's overflow is not the table's.
    const box = table.parentElement;
    const own = box.children.length === 1 && box !== article;
    const content = Math.max(own ? box.scrollWidth - box.clientWidth : 0, table.scrollWidth - table.clientWidth);
    const width = table.getBoundingClientRect().width;
    const over = Math.max(content, Math.ceil(width - column));
    if (over > 1) {
      const head = table.querySelector('th, td');
      const heading = table.closest('section') && table.closest('section').querySelector('h1, h2, h3, h4');
      tables.push({index, over: Math.round(over), width: Math.round(width),
                   section: heading ? heading.textContent.replace('#', '').trim() : '',
                   first: head ? head.textContent.trim().slice(0, 40) : ''});
    }
  });
  // A word or number of a table cell split across two lines: the table was squeezed below its content's width.
  // A run of letters and digits, or a number (signed after a space); a line may break at the punctuation between.
  const broken = [];
  document.querySelectorAll('article table td, article table th').forEach(td => {
    const walker = document.createTreeWalker(td, NodeFilter.SHOW_TEXT);
    for (let node = walker.nextNode(); node; node = walker.nextNode()) {
      for (const match of node.data.matchAll(/(?<![\w.])[-+]?\d[\d.,]*(?:e[-+]?\d+)?%?|[A-Za-z0-9]+/g)) {
        const range = document.createRange();
        range.setStart(node, match.index);
        range.setEnd(node, match.index + match[0].length);
        const lines = new Set([...range.getClientRects()].filter(r => r.width > 0).map(r => Math.round(r.top)));
        if (lines.size > 1) broken.push(match[0]);
      }
    }
  });
  const images = [...document.images].filter(img => img.complete && img.naturalWidth === 0)
                                     .map(img => img.getAttribute('src'));
  const pending = [...document.images].filter(img => !img.complete).map(img => img.getAttribute('src'));
  return {height: document.documentElement.scrollHeight, column: Math.round(column),
          tables_total: document.querySelectorAll('article table').length, wide_tables: tables,
          broken_words: broken,
          images_total: document.images.length, missing_images: images.concat(pending),
          math_errors: document.querySelectorAll('mjx-merror').length};
})()
"""


def find_chromium() -> str | None:
    """The Chromium executable: ``$CHROMIUM`` or the first of the usual names on the PATH."""
    if os.environ.get("CHROMIUM"):
        return os.environ["CHROMIUM"]
    return next((path for path in map(shutil.which, CHROMIUM_NAMES) if path), None)


class Browser:
    """One headless Chromium with one tab, driven over the DevTools protocol.

    Args:
        executable: Chromium's executable (default ``find_chromium()``).
        width: The window's width in CSS px.
        height: The window's height in CSS px.
    """

    def __init__(self, executable: str | None = None, width: int = WIDTH, height: int = HEIGHT):
        from websockets.sync.client import connect

        executable = executable or find_chromium()
        if not executable:
            raise FileNotFoundError("no Chromium on the PATH (apt-get install chromium, or set CHROMIUM)")
        self._profile = tempfile.mkdtemp(prefix="ur3-gym-chromium-")
        # --no-sandbox: CI runs as root in a container, where Chromium's sandbox cannot start.
        self._process = subprocess.Popen(
            [executable, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--mute-audio",
             "--disable-extensions", "--allow-file-access-from-files", "--remote-debugging-port=0",
             f"--user-data-dir={self._profile}", f"--window-size={width},{height}", "about:blank"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        port = self._port()
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as answer:
            tab = next(t for t in json.load(answer) if t.get("type") == "page")
        self._socket = connect(tab["webSocketDebuggerUrl"], max_size=2 ** 26, open_timeout=10).__enter__()
        self._id = 0
        self.events: list[dict] = []
        for domain in ("Page", "Runtime", "Log"):
            self.call(f"{domain}.enable")
        self.call("Emulation.setDeviceMetricsOverride", width=width, height=height, deviceScaleFactor=1, mobile=False)

    def _port(self, timeout: float = 20.0) -> int:
        """Chromium's debugging port, from the file it writes into its profile once it listens."""
        path = pathlib.Path(self._profile) / "DevToolsActivePort"
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if path.exists() and path.read_text().strip():
                return int(path.read_text().split()[0])
            if self._process.poll() is not None:
                raise RuntimeError(f"Chromium exited with {self._process.returncode} before it listened")
            time.sleep(0.05)
        raise TimeoutError("Chromium did not open its debugging port")

    def call(self, method: str, timeout: float = 30.0, **params):
        """Send one protocol command and return its result; the events that arrive meanwhile go to ``events``."""
        self._id += 1
        self._socket.send(json.dumps({"id": self._id, "method": method, "params": params}))
        end = time.monotonic() + timeout
        while True:
            message = json.loads(self._socket.recv(timeout=max(0.01, end - time.monotonic())))
            if message.get("id") == self._id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})
            self.events.append(message)

    def wait_for(self, event: str, timeout: float = 30.0) -> dict:
        """The next event named ``event`` (those before it stay in ``events``)."""
        for i, message in enumerate(self.events):
            if message.get("method") == event:
                return self.events.pop(i)
        end = time.monotonic() + timeout
        while True:
            message = json.loads(self._socket.recv(timeout=max(0.01, end - time.monotonic())))
            if message.get("method") == event:
                return message
            self.events.append(message)

    def open(self, url: str) -> None:
        """Load ``url`` and wait for its load event; the events of the page before are dropped."""
        self.events.clear()
        self.call("Page.navigate", url=url)
        self.wait_for("Page.loadEventFired")

    def evaluate(self, expression: str, timeout: float = 30.0):
        """The value of a JavaScript expression in the page (a promise is awaited)."""
        result = self.call("Runtime.evaluate", timeout=timeout, expression=expression, awaitPromise=True,
                           returnByValue=True)
        if "exceptionDetails" in result:
            details = result["exceptionDetails"]
            raise RuntimeError(details.get("exception", {}).get("description") or details.get("text"))
        return result["result"].get("value")

    def errors(self) -> list[str]:
        """The script errors of the page so far: uncaught exceptions, ``console.error``, failed resources."""
        out = []
        for message in self.events:
            method, params = message.get("method"), message.get("params", {})
            if method == "Runtime.exceptionThrown":
                details = params["exceptionDetails"]
                out.append(details.get("exception", {}).get("description") or details.get("text", ""))
            elif method == "Runtime.consoleAPICalled" and params.get("type") == "error":
                out.append(" ".join(str(arg.get("value", arg.get("description", ""))) for arg in params["args"]))
            elif method == "Log.entryAdded" and params["entry"].get("level") == "error":
                entry = params["entry"]
                out.append(f"{entry.get('text', '')} {entry.get('url', '')}".strip())
        return out

    def close(self) -> None:
        """Stop Chromium and remove its profile."""
        try:
            self._socket.close()
        finally:
            self._process.terminate()
            try:
                self._process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._process.kill()
            shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def pages(build: pathlib.Path = BUILD) -> list[pathlib.Path]:
    """The built site's pages (every HTML file outside ``SKIP_DIRS``), sorted."""
    return sorted(p for p in build.rglob("*.html") if not SKIP_DIRS & set(p.relative_to(build).parts))


def measure(browser: Browser, page: pathlib.Path) -> dict:
    """One page's measurements (``MEASURE``) and its script errors."""
    browser.open(page.resolve().as_uri())
    report = browser.evaluate(MEASURE)
    report["errors"] = browser.errors()
    return report


def problems(report: dict, name: str = "") -> list[str]:
    """What fails on one page (``name``, relative to the build).

    Its tables wider than their room or squeezed (a word broken across lines), missing images, script and maths
    errors.
    """
    out = [f"table {t['index']} ({t['section']!r}, first cell {t['first']!r}) is {t['over']} px wider than its room"
           for t in report["wide_tables"]]
    if report["broken_words"] and name not in BREAK_ANYWHERE:
        words = report["broken_words"]
        out.append(f"{len(words)} word(s) of tables broken across lines (a column too narrow): {words[:5]}")
    out += [f"image did not load: {src}" for src in report["missing_images"]]
    out += [f"script error: {text}" for text in report["errors"]]
    if report["math_errors"]:
        out.append(f"{report['math_errors']} formula(s) MathJax could not typeset")
    return out


def check(build: pathlib.Path = BUILD, executable: str | None = None) -> dict[str, dict]:
    """Every page's report, by its path relative to ``build``."""
    out = {}
    with Browser(executable) as browser:
        for page in pages(build):
            out[page.relative_to(build).as_posix()] = measure(browser, page)
    return out


def summary(reports: dict[str, dict]) -> str:
    """The site's figures: the tallest page, the tables wider than their room (count, widest), per page."""
    tallest = max(reports.items(), key=lambda item: item[1]["height"])
    wide = [(name, t) for name, r in reports.items() for t in r["wide_tables"]]
    tables = sum(r["tables_total"] for r in reports.values())
    lines = [f"{len(reports)} pages; tallest {tallest[0]}: {tallest[1]['height']:,} px; "
             f"{len(wide)} of {tables} tables wider than their room"
             + (f", the widest by {max(t['over'] for _, t in wide)} px" if wide else "")]
    for name, report in reports.items():
        if report["wide_tables"] or problems(report, name):
            over = max((t["over"] for t in report["wide_tables"]), default=0)
            lines.append(f"  {name}: {report['height']:,} px, {len(report['wide_tables'])} of "
                         f"{report['tables_total']} tables wide (max {over} px), "
                         f"{len(report['broken_words'])} broken words, "
                         f"{len(report['missing_images'])} missing images, {len(report['errors'])} script errors, "
                         f"{report['math_errors']} maths errors")
    return "\n".join(lines)


def main(argv=None) -> int:
    """Command line: check the built site, print the summary and each problem; 1 if there is one."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build", type=pathlib.Path, default=BUILD, help="the built site (docs/_build/html)")
    parser.add_argument("--json", type=pathlib.Path, help="write every page's measurements there")
    parser.add_argument("--chromium", help="Chromium's executable (default: $CHROMIUM or the PATH's)")
    args = parser.parse_args(argv)
    start = time.monotonic()
    reports = check(args.build, args.chromium)
    if args.json:
        args.json.write_text(json.dumps(reports, indent=1) + "\n")
    print(summary(reports))
    failed = {name: problems(report, name) for name, report in reports.items() if problems(report, name)}
    for name, found in failed.items():
        for text in found:
            print(f"{name}: {text}", file=sys.stderr)
    print(f"checked in {time.monotonic() - start:.1f} s")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
