"""The operator page in a real browser: ``objectworld up``, a patrol of ``tiny``, then
headless Chromium (Debian's ``chromium`` + ``chromium-driver``, driven by Selenium) logs in,
opens a class and an instance, moves the time slider, asks where class 3 was last seen, lists
changes and the jobs, and checks each answer on the page against the API's. Skipped, with
the reason, where Chromium is not installed (``make test`` installs it).

With ``OBJECTWORLD_UI_SCREENSHOTS=DIR`` the screenshots of each view go to DIR
(``make ui-screenshots`` writes them to ``docs/ui/``)."""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pymongo
import pytest

from api.client import Client
from bench.runner import RunningService, running_service
from service.embedded import discover
from service.queue.manager import JobManager
from sim.robot import patrol
from sim.world import load_world

pytestmark = [pytest.mark.browser, pytest.mark.slow]

XSS_REGION = "<script>alert(1)</script>"
XSS_ERROR = '<img src=x onerror="document.title=1">'
TIMEOUT_S = 30


def _find(*names: str) -> str | None:
    for name in names:
        found = shutil.which(name)
        if found:
            return found
    return None


@pytest.fixture(scope="module")
def chromium() -> tuple[str, str]:
    browser = _find("chromium", "chromium-browser", "google-chrome")
    driver = _find("chromedriver", "chromium-driver")
    if browser is None or driver is None:
        pytest.skip(
            "operator page browser tests NOT RUN: Chromium or chromedriver missing "
            "(apt-get install chromium chromium-driver; make test installs them)"
        )
    pytest.importorskip("selenium", reason="operator page browser tests need selenium")
    return browser, driver


@pytest.fixture(scope="module")
def world() -> Iterator[dict[str, Any]]:
    """The service with tiny patrolled, a region whose name is markup, and a dead job."""
    with running_service(workers=1) as service, Client(service.url, service.admin_key) as admin:
        robot = Client(service.url, admin.create_key("robot", name="sim").api_key)
        posted = [accepted.frame_id for _, accepted in patrol(load_world("tiny"), robot)]
        admin.wait_for_frames(posted, timeout_s=600)
        robot.close()
        admin.put_region("tiny", XSS_REGION, [[2.2, 1.5], [2.9, 1.5], [2.9, 2.1], [2.2, 2.1]])
        operator = admin.create_key("operator", name="op").api_key
        yield {"service": service, "admin": admin, "operator": operator,
               "dead_job": _dead_job(service)}  # fmt: skip


def _dead_job(service: RunningService) -> str:
    """A dead-lettered job of a kind no worker runs, with markup in its error."""
    client: pymongo.MongoClient[dict[str, Any]] = pymongo.MongoClient(discover(service.data_dir))
    try:
        jobs = JobManager(client["objectworld"])
        queued = jobs.enqueue("ui_probe", {"note": "made dead by the UI test"})
        job = jobs.claim("ui-test", ["ui_probe"])
        assert job is not None and job.id == queued.id
        jobs.fail(job, "ui-test", XSS_ERROR, retry_at=None)
        return job.id
    finally:
        client.close()


@pytest.fixture
def page(chromium: tuple[str, str], world: dict[str, Any]) -> Iterator[Any]:
    from selenium import webdriver
    from selenium.common.exceptions import WebDriverException
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = chromium[0]
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1280,1300"):  # fmt: skip
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    try:
        driver = webdriver.Chrome(service=Service(chromium[1]), options=options)
    except WebDriverException as exc:  # the machine's browser, not the page, is at fault
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        pytest.skip(f"operator page browser tests NOT RUN: Chromium did not start ({first})")
    driver.set_script_timeout(TIMEOUT_S)
    try:
        yield driver
    finally:
        driver.quit()


def _waiter(driver: Any) -> Any:
    """A wait that retries when the page replaced an element between finding and reading
    it (a view drawn anew), as a person would look again."""
    from selenium.common.exceptions import StaleElementReferenceException
    from selenium.webdriver.support.ui import WebDriverWait

    return WebDriverWait(driver, TIMEOUT_S, ignored_exceptions=[StaleElementReferenceException])


def _wait(driver: Any, css: str) -> Any:
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ec

    return _waiter(driver).until(ec.presence_of_element_located((By.CSS_SELECTOR, css)))


def _until(driver: Any, condition: Any) -> Any:
    return _waiter(driver).until(lambda d: condition(d))


def _shot(driver: Any, name: str, tmp_path: Path) -> None:
    """The whole page (the window made as tall as the page for the picture)."""
    folder = Path(os.environ.get("OBJECTWORLD_UI_SCREENSHOTS") or tmp_path)
    folder.mkdir(parents=True, exist_ok=True)
    size = driver.get_window_size()
    height = driver.execute_script("return document.documentElement.scrollHeight")
    driver.set_window_size(size["width"], max(600, min(int(height) + 160, 4000)))
    driver.save_screenshot(str(folder / f"{name}.png"))
    driver.set_window_size(size["width"], size["height"])


def _login(driver: Any, url: str, key: str) -> None:
    from selenium.webdriver.common.by import By

    driver.get(f"{url}/ui")
    _wait(driver, "#key").send_keys(key)
    driver.find_element(By.CSS_SELECTOR, "#login-form button").click()
    _wait(driver, "#nav:not([hidden])")


def _console_errors(driver: Any) -> list[dict[str, Any]]:
    return [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]


def _alert_shown(driver: Any) -> bool:
    from selenium.common.exceptions import NoAlertPresentException

    try:
        driver.switch_to.alert  # noqa: B018 - raises when there is none
    except NoAlertPresentException:
        return False
    return True


def _slide(driver: Any, slider: Any, at: int) -> None:
    """Move the time slider as a drag ends, and wait for the map drawn at that time."""
    from selenium.webdriver.common.by import By

    driver.execute_script(
        "const s = arguments[0]; s.value = arguments[1];"
        "s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change'));",
        slider, at,
    )  # fmt: skip
    _until(driver, lambda d: d.find_element(By.ID, "map-svg").get_attribute("data-at") == str(at))


def _stamp(text: str) -> datetime:
    return datetime.fromisoformat(text.replace("Z", "+00:00")).astimezone(UTC)


def test_operator_walks_through_every_view(page: Any, world: dict[str, Any], tmp_path: Path):
    from selenium.webdriver.common.by import By

    url, admin = world["service"].url, world["admin"]
    page.get(f"{url}/ui")
    _wait(page, "#key")
    _shot(page, "login", tmp_path)
    _login(page, url, world["operator"])
    assert page.find_element(By.ID, "who").get_attribute("data-role") == "operator"

    # classes: one row per class the API lists, each with its exemplar crops
    _until(page, lambda d: d.find_elements(By.CSS_SELECTOR, "#classes img.thumb[src^='blob:']"))
    classes = admin.list_classes()
    rows = page.find_elements(By.CSS_SELECTOR, "#classes tbody tr")
    assert [int(r.get_attribute("data-class")) for r in rows] == [c.class_id for c in classes]
    _until(page, lambda d: all(
        i.get_attribute("src") for i in d.find_elements(By.CSS_SELECTOR, "#classes img.thumb")))
    _shot(page, "classes", tmp_path)

    # class 3 → its instances, as the API lists them
    page.find_element(By.CSS_SELECTOR, "#classes tr[data-class='3'] a").click()
    _wait(page, "#instances .card")
    cards = page.find_elements(By.CSS_SELECTOR, "#instances .card")
    expected = [i.instance_id for i in admin.list_instances(class_id=3)]
    assert [int(c.get_attribute("data-instance")) for c in cards] == expected
    _shot(page, "class", tmp_path)

    # an instance: its sightings in time order, a frame with the segment outlined
    cards[0].click()
    _wait(page, "#timeline .sighting")
    shown = [e.get_attribute("data-segment")
             for e in page.find_elements(By.CSS_SELECTOR, "#timeline .sighting")]  # fmt: skip
    assert shown == [s.segment_id for s in admin.instance_history(expected[0])]
    page.find_elements(By.CSS_SELECTOR, "#timeline .sighting")[0].click()
    canvas = _wait(page, "#frame-canvas")
    assert canvas.get_attribute("data-segment") == shown[0]
    outlined = page.execute_script(
        "const c = document.getElementById('frame-canvas').getContext('2d');"
        "const d = c.getImageData(0, 0, c.canvas.width, c.canvas.height).data; let n = 0;"
        "for (let i = 0; i < d.length; i += 4)"
        "  if (d[i] === 255 && d[i + 1] === 0 && d[i + 2] === 200) n++;"
        "return n;"
    )
    assert outlined > 20  # the mask's outline drawn over the colour image
    _shot(page, "instance", tmp_path)

    # the map: planes, the region named as markup shown as text, instances at the end
    page.get(f"{url}/ui#/map/tiny")
    _wait(page, "circle.object")
    at_end = admin.objects_at("tiny")  # now: every frame is older
    drawn = {int(c.get_attribute("data-instance"))
             for c in page.find_elements(By.CSS_SELECTOR, "circle.object")}  # fmt: skip
    assert drawn == {o.instance_id for o in at_end.data}
    labels = [t.text for t in page.find_elements(By.CSS_SELECTOR, ".region-label")]
    assert labels == [XSS_REGION]
    assert page.find_element(By.CSS_SELECTOR, "#regions li").text == XSS_REGION
    assert not page.find_elements(By.CSS_SELECTOR, "main script") and not _alert_shown(page)
    assert page.find_elements(By.CSS_SELECTOR, "polygon.plane")

    # the time slider to the middle of the first session: the API's objects at that time
    slider = page.find_element(By.ID, "time-slider")
    first, last = int(slider.get_attribute("min")), int(slider.get_attribute("max"))
    at = first + 2
    _slide(page, slider, at)
    then = admin.objects_at("tiny", at=str(at))
    drawn = {int(c.get_attribute("data-instance"))
             for c in page.find_elements(By.CSS_SELECTOR, "circle.object")}  # fmt: skip
    assert drawn == {o.instance_id for o in then.data} and then.count > 0
    assert page.find_element(By.ID, "object-count").text.startswith(f"{then.count} instances")

    # where was class 3 last seen? the answer line against the API's
    page.find_element(By.ID, "last-seen-class").send_keys("3")
    page.find_element(By.CSS_SELECTOR, "#last-seen-form button").click()
    answer = _wait(page, "#last-seen-answer")
    api_answer = admin.class_last_seen(3)
    assert answer.get_attribute("data-segment") == api_answer.segment_id
    assert _stamp(answer.get_attribute("data-stamp")) == api_answer.stamp
    assert api_answer.frame_id in answer.text and f"map {api_answer.map_id}" in answer.text
    assert f"{api_answer.position.x:.2f}, {api_answer.position.y:.2f}" in answer.text
    _wait(page, "#last-seen-mark")

    # changes in the later half of the map's time: listed as the API answers them
    page.find_element(By.CSS_SELECTOR, "#changes-form button").click()
    _until(page, lambda d: d.find_element(By.ID, "changes").text)
    start = page.find_element(By.ID, "changes-from").get_attribute("value")
    end = page.find_element(By.ID, "changes-to").get_attribute("value")
    iso = [s.replace(" UTC", "Z").replace(" ", "T") for s in (start, end)]
    api_changes = admin.changes("tiny", start=iso[0], end=iso[1])
    listed = page.find_elements(By.CSS_SELECTOR, "#changes li")
    assert [li.get_attribute("class") for li in listed] == [c.kind for c in api_changes.data]
    assert api_changes.count > 0  # tiny moves an object between its sessions
    _slide(page, slider, last)  # back to the end: the state the answer and the changes end at
    assert len(page.find_elements(By.CSS_SELECTOR, "circle.object")) == at_end.count
    _shot(page, "map", tmp_path)

    # jobs: counts as the API's; the dead job's markup error as text, no retry for operators
    page.get(f"{url}/ui#/jobs")
    _wait(page, "#frames tbody tr")
    counts = admin.job_counts()
    badges = {li.get_attribute("data-state"): li.text
              for li in page.find_elements(By.CSS_SELECTOR, "#job-counts li")}  # fmt: skip
    assert badges == {k: f"{k} {v}" for k, v in counts.items()}
    row = page.find_element(By.CSS_SELECTOR, f"tr[data-job='{world['dead_job']}']")
    assert XSS_ERROR in row.text and page.title == "objectworld"
    assert not row.find_elements(By.CSS_SELECTOR, "button.retry")
    frames = page.find_elements(By.CSS_SELECTOR, "#frames tbody tr")
    newest = admin.list_frames()
    assert len(frames) == min(20, len(newest))
    assert not _console_errors(page), _console_errors(page)


def test_admin_retries_a_dead_job_and_logs_out(page: Any, world: dict[str, Any], tmp_path: Path):
    from selenium.webdriver.common.by import By

    url, admin = world["service"].url, world["admin"]
    _login(page, url, world["service"].admin_key)
    page.get(f"{url}/ui#/jobs")
    row = _wait(page, f"tr[data-job='{world['dead_job']}']")
    _shot(page, "jobs", tmp_path)
    row.find_element(By.CSS_SELECTOR, "button.retry").click()
    _until(page, lambda d: "queued again" in d.find_element(By.ID, "jobs-note").text)
    assert admin.get_job(world["dead_job"]).state.value == "queued"
    admin.request("POST", f"/v1/jobs/{world['dead_job']}/cancel")  # no worker runs its kind
    page.find_element(By.ID, "logout").click()
    _wait(page, "#login:not([hidden])")
    assert page.execute_script("return sessionStorage.length") == 0
    page.refresh()
    _wait(page, "#login:not([hidden])")  # the key is gone: the page asks again
    assert not _console_errors(page), _console_errors(page)


def test_robot_key_and_wrong_key_are_turned_away(page: Any, world: dict[str, Any]):
    from selenium.webdriver.common.by import By

    url, admin = world["service"].url, world["admin"]
    robot_key = admin.create_key("robot", name="r").api_key
    page.get(f"{url}/ui")
    _wait(page, "#key").send_keys(robot_key)
    page.find_element(By.CSS_SELECTOR, "#login-form button").click()
    _until(page, lambda d: "robot key" in d.find_element(By.ID, "login-error").text)
    page.find_element(By.ID, "key").send_keys("not-a-key")
    page.find_element(By.CSS_SELECTOR, "#login-form button").click()
    _until(page, lambda d: "refused" in d.find_element(By.ID, "login-error").text)
    assert page.find_element(By.ID, "nav").get_attribute("hidden") is not None
