"""Debian's Chromium driven by Playwright, and axe-core for the accessibility check; nothing
here downloads a browser. ``missing()`` says why the browser tests cannot run (they skip
locally and fail in CI, as the PostgreSQL tests do); ``scripts/browser_deps.sh`` installs
both (``make browser-deps``)."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
CHROMIUM = Path(os.environ.get("SAMIL_CHROMIUM", "/usr/bin/chromium"))
AXE = Path(os.environ.get("SAMIL_AXE_JS", REPO / ".cache/npm/node_modules/axe-core/axe.min.js"))
# where the browser test photographs the pages: docs/screenshots/ only when asked
# (``SAMIL_SCREENSHOTS=docs/screenshots``), so that a test run leaves the work tree as it was
SCREENSHOTS = Path(
    os.environ.get("SAMIL_SCREENSHOTS", Path(tempfile.gettempdir()) / "samil-screenshots")
)


def missing() -> str | None:
    """None when the browser tests can run here, else why not."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "the playwright package is not installed (pip install -e '.[dev]')"
    if not CHROMIUM.is_file() and not shutil.which(str(CHROMIUM)):
        return f"no Chromium at {CHROMIUM} (apt-get install chromium; or SAMIL_CHROMIUM)"
    if not AXE.is_file():
        return f"no axe-core at {AXE} (npm install --prefix .cache/npm axe-core; make browser-deps)"
    return None


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


def launch(playwright):  # noqa: ANN001, ANN201 (a playwright Browser)
    """Headless Debian Chromium (``--no-sandbox``: the tests may run as root)."""
    return playwright.chromium.launch(
        executable_path=str(CHROMIUM), headless=True, args=["--no-sandbox"]
    )


def axe(page) -> dict:  # noqa: ANN001 (a playwright Page)
    """Inject axe-core into the page and run it: ``{impact: [rule ids]}`` of the violations."""
    page.add_script_tag(content=AXE.read_text())
    result = page.evaluate("async () => await axe.run(document)")
    out: dict[str, list[str]] = {}
    for v in result["violations"]:
        out.setdefault(v["impact"] or "none", []).append(v["id"])
    return out
