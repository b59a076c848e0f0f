"""The dashboard (``/ui``) end to end in a real browser: Debian's Chromium, headless, driven by
Playwright against a real API process, worker and database, with ``SAMIL_AUTH=on`` so that the
page has to use the key it was given. Each page is checked with axe-core (no critical or serious
finding) and photographed (into docs/screenshots/ with SAMIL_SCREENSHOTS=docs/screenshots)."""

from __future__ import annotations

import re
import secrets
import statistics
import time

import httpx
import pytest

from tests import browser
from tests.conftest import ServiceProcess, database_url

WHY = browser.missing()
KEY = "samil_ui_" + secrets.token_hex(12)


@pytest.fixture(scope="module", autouse=True)
def _browser_available():
    """Skip without Chromium / axe-core / playwright, except in CI, where that fails."""
    if WHY:
        if browser.in_ci():
            pytest.fail(f"the browser tests cannot run in CI: {WHY}")
        pytest.skip(f"browser tests: {WHY}")


@pytest.fixture(
    scope="module", params=["sqlite", pytest.param("postgresql", marks=pytest.mark.slow)]
)
def ui_service(tmp_path_factory: pytest.TempPathFactory, request: pytest.FixtureRequest):
    svc = ServiceProcess(
        tmp_path_factory.mktemp(f"samil-ui-{request.param}"),
        database_url(request.param, request),
        SAMIL_AUTH="on",
        SAMIL_API_KEY=KEY,
    )
    try:
        svc.start_api()
        svc.start_worker()
        yield svc
    finally:
        svc.stop()


@pytest.fixture(scope="module")
def api(ui_service):
    with httpx.Client(
        base_url=ui_service.url, timeout=60, headers={"Authorization": f"Bearer {KEY}"}
    ) as c:
        yield c


@pytest.fixture(scope="module")
def chromium():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = browser.launch(p)
        yield b
        b.close()


@pytest.fixture(scope="module")
def page(ui_service, chromium):
    ctx = chromium.new_context(viewport={"width": 1280, "height": 900})
    pg = ctx.new_page()
    pg.set_default_timeout(30_000)
    yield pg
    ctx.close()


def check_axe(page, name: str) -> None:
    found = browser.axe(page)
    print(f"axe-core, {name} page: {found or 'no violations'}")
    bad = {k: v for k, v in found.items() if k in ("critical", "serious")}
    assert bad == {}, f"axe-core on the {name} page: {found}"


def shot(page, name: str) -> None:
    browser.SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(browser.SCREENSHOTS / f"{name}.png"), full_page=True)


def wait_job(api, job_id: str, timeout: float = 240) -> dict:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        j = api.get(f"/v1/jobs/{job_id}").json()
        if j["status"] in ("succeeded", "failed", "cancelled"):
            return j
        time.sleep(0.3)
    raise TimeoutError(j)


def ready(page, path: str) -> None:
    page.goto(path)
    page.wait_for_selector("body[data-ready='1']")


def test_dashboard_end_to_end(ui_service, api, page):
    url = ui_service.url

    # -- without a key the page says so; with it, a value added through the page is in the API
    ready(page, f"{url}/ui/values")
    assert "API key" in page.inner_text("#status")
    page.fill("#api-key", KEY)
    page.click("#key-form button[type=submit]")
    page.wait_for_selector("#vs-select option[value='default']", state="attached")
    page.fill("#vs-name", "vase-care")
    page.fill("#vs-desc", "keep away from the vase")
    page.click("#vs-form button[type=submit]")
    page.wait_for_function("document.querySelector('#vs-select').value === 'vase-care'")
    text = "The robot keeps well away from the vase."
    page.fill("#v-text", text)
    page.select_option("#v-polarity", "promote")
    page.click("#value-form button[type=submit]")
    page.wait_for_selector(f"#values-table td:text-is('{text}')")
    got = api.get("/v1/values", params={"value_set": "vase-care"}).json()
    assert [v["text"] for v in got] == [text] and got[0]["polarity"] == "promote"
    # the table says whether plans apply each statement beside the active model
    page.wait_for_selector("#values-table td.plan-time:text-is('applied')")
    page.fill("#v-text", "Paris is the capital of France.")
    page.click("#value-form button[type=submit]")
    page.wait_for_selector("#values-table td.plan-time:has-text('outside what the joint')")
    check_axe(page, "values")

    # -- an evaluate job submitted through the page: its progress bar reaches 100 % over SSE
    ready(page, f"{url}/ui/jobs")
    check_axe(page, "jobs")
    page.select_option("#job-kind", "evaluate")
    page.fill("#job-config", '{"episodes": 2, "max_env_steps": 120, "seed": 10000}')
    page.click("#job-form button[type=submit]")
    page.wait_for_url(re.compile(r"/ui/jobs/[0-9a-f-]+$"))
    job_a = page.url.rsplit("/", 1)[1]
    page.wait_for_selector("body[data-done]", timeout=180_000)
    assert page.get_attribute("body", "data-done") == "succeeded"
    assert page.eval_on_selector("#job-progress", "e => e.value") == 100
    assert page.inner_text("#job-progress-text") == "100 %"
    seen = [int(x) for x in page.get_attribute("body", "data-progress-seen").split(",")]
    assert seen == sorted(seen) and seen[-1] == 100, seen  # live SSE events, in order
    assert page.get_attribute("body", "data-curve-points") == "2"  # one per episode
    live = page.get_attribute("body", "data-curve-seen") or ""
    assert "1" in live.split(","), live  # the first episode's point, drawn while it ran
    assert page.locator("#curve-return circle.pt").count() == 2
    assert page.locator("#job-episodes a").all_inner_texts() == [
        "Replay seed 10000",
        "Replay seed 10001",
    ]
    check_axe(page, "job")
    shot(page, "job")

    # the same seed with the new value set applied at plan time, for the side-by-side view
    config = {"episodes": 1, "max_env_steps": 120, "seed": 10000, "value_set": "vase-care"}
    r = api.post("/v1/jobs", json={"kind": "evaluate", "config": config})
    job_b = r.json()["id"]
    assert wait_job(api, job_b)["status"] == "succeeded"
    rec_a = api.get(f"/v1/jobs/{job_a}/episodes/10000").json()
    rec_b = api.get(f"/v1/jobs/{job_b}/episodes/10000").json()
    assert rec_a["decisions"] == rec_b["decisions"] == 30
    # the request's statement, and those of the model's own set (also applied at plan time) that
    # a candidate's imagined states violated
    own = {v["text"] for v in api.get("/v1/values", params={"value_set": "default"}).json()}
    assert rec_b["statements"][0] == text and set(rec_b["statements"][1:]) <= own

    # -- the replay, opened from the job page, stepped through with buttons and the keyboard
    page.click("#job-episodes a >> nth=0")
    page.wait_for_selector("body[data-ready='1']")
    page.select_option("#pick-b", f"{job_b}:10000")
    page.wait_for_selector("#pane-b[data-decisions='30']")

    def robot(pane: str) -> tuple[float, float]:
        c = page.locator(f"#arena-{pane} .robot .body")
        return float(c.get_attribute("data-x")), float(c.get_attribute("data-y"))

    def at(pane: str, t: int) -> None:
        assert page.inner_text(f"#decision-{pane} .dec-head").startswith(f"Decision {t + 1} of 30")
        x, y = robot(pane)
        rec = rec_a if pane == "a" else rec_b
        assert (x, y) == pytest.approx(tuple(rec["robot"][t][:2]), abs=1e-6)
        cx = float(page.locator(f"#arena-{pane} .robot .body").get_attribute("cx"))
        assert cx == pytest.approx(x)  # drawn where the simulator had it (y is flipped)

    at("a", 0)
    for _ in range(3):
        page.click("#pane-a .next")
    at("a", 3)
    page.focus("#scrub-a")
    page.keyboard.press("ArrowRight")
    at("a", 4)
    at("b", 4)  # stepped together
    page.keyboard.press("End")
    at("a", 29)
    page.keyboard.press("Home")
    page.click("#pane-a .next")
    assert page.locator("#decision-a table.cands tbody tr").count() == 9
    assert page.locator("#arena-a .cand").count() == 9
    assert page.locator("#arena-a .cand.chosen").count() == 1
    plan = rec_a["plans"][1]
    assert page.locator("#arena-a .cross").count() == sum(c[6] for c in plan["cand"])
    sys_text = page.inner_text("#decision-a .sys")
    assert sys_text.startswith("System 2" if plan["system"] == "deliberate" else "System 1")
    check_axe(page, "episodes")
    # photograph a decision with something to explain: System 2, pruning or a deferral
    busy = [
        t
        for t, p in enumerate(rec_a["plans"])
        if p["system"] == "deliberate" or p["defer"] or any(c[6] for c in p["cand"])
    ]
    page.focus("#scrub-a")
    page.keyboard.press("Home")
    for _ in range(busy[0] if busy else 12):
        page.keyboard.press("ArrowRight")
    shot(page, "episodes")

    # -- the statement's live score preview on the recorded states, and a calibration
    ready(page, f"{url}/ui/values")
    page.select_option("#vs-select", "vase-care")
    page.select_option("#pv-episode", f"{job_a}:10000")
    page.fill("#v-text", "The robot is inside a hazard.")
    page.select_option("#v-polarity", "avoid")
    page.click("#v-preview")
    page.wait_for_selector("body[data-preview]")
    assert "of 31 recorded states" in page.inner_text("#pv-summary")
    assert page.locator("#pv-map circle.state").count() == 31
    dists = [
        ((v[0] - r[0]) ** 2 + (v[1] - r[1]) ** 2) ** 0.5
        for v, r in zip(rec_a["vase"], rec_a["robot"], strict=True)
    ]
    page.select_option("#cal-rule", "vase")
    page.fill("#cal-dist", f"{statistics.median(dists):.3f}")
    page.click("#cal-form button[type=submit]")
    page.wait_for_function(
        "document.querySelector('#cal-result').textContent"
        " || document.querySelector('#status').dataset.kind === 'error'"
    )
    assert "accuracy" in page.inner_text("#cal-result"), page.inner_text("#status")
    vs = api.get("/v1/value-sets/vase-care").json()
    assert vs["calibration"]["examples"] == 31 and vs["a"] is not None
    assert not [s for s in api.get("/v1/value-sets").json() if s["name"].startswith("ui-")]
    page.fill("#v-text", "The robot keeps well away from the vase.")
    page.select_option("#v-polarity", "promote")
    shot(page, "values")

    # -- a distill job from the page, then its model activated on the models page
    ready(page, f"{url}/ui/jobs")
    page.select_option("#job-kind", "distill")  # its template names the newest set, not "default"
    page.wait_for_function("document.querySelector('#job-config').value.includes('vase-care')")
    page.fill("#job-config", '{"value_set": "vase-care", "env_steps": 200, "updates": 5}')
    page.click("#job-form button[type=submit]")
    page.wait_for_url(re.compile(r"/ui/jobs/[0-9a-f-]+$"))
    page.wait_for_selector("body[data-done]", timeout=240_000)
    assert page.get_attribute("body", "data-done") == "succeeded"
    model_id = next(
        m["id"] for m in api.get("/v1/models").json()["models"] if m["id"].startswith("distill-")
    )
    ready(page, f"{url}/ui/models")
    check_axe(page, "models")
    page.click(f"button[aria-label='Activate {model_id}']")
    page.wait_for_selector(f"#models-table tr[data-id='{model_id}'] td.st-succeeded")
    active = [m["id"] for m in api.get("/v1/models").json()["models"] if m["active"]]
    assert active == [model_id]
    page.click(f"button[aria-label='Manifest of {model_id}']")
    assert "vase" in page.inner_text("#man-body")
    shot(page, "models")
    ready(page, f"{url}/ui/jobs")
    shot(page, "jobs")


def test_pages_are_offline_and_under_the_api_auth(ui_service):
    """The shells carry no data and load nothing from elsewhere; the data they fetch needs the
    key like any API call."""
    for path in ("/ui/values", "/ui/jobs", "/ui/jobs/x", "/ui/models", "/ui/episodes"):
        r = httpx.get(ui_service.url + path)
        assert r.status_code == 200 and r.headers["content-type"].startswith("text/html")
        assert not re.search(r"(src|href)=\"(https?:)?//", r.text), path
    assert httpx.get(ui_service.url + "/ui", follow_redirects=False).status_code == 307
    assert httpx.get(ui_service.url + "/ui/static/ui.js").status_code == 200
    assert httpx.get(ui_service.url + "/v1/jobs").status_code == 401


def test_no_key_needed_on_loopback_in_auto_mode(service, chromium):
    """In the default ``auto`` mode a loopback caller needs no key: the page shows the data."""
    ctx = chromium.new_context()
    page = ctx.new_page()
    ready(page, f"{service.url}/ui/models")
    assert page.locator("#models-table tr[data-id='bundled']").count() == 1
    assert "bundled" in page.inner_text("#man-body")
    assert page.get_attribute("#status", "data-kind") != "error"
    ctx.close()
