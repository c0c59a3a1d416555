"""The console's Run page in a Playwright page, as the cells' browser tests drive it."""

from __future__ import annotations

__all__ = ["start_all_manual", "stop_run"]


def start_all_manual(pg, url: str, token: str | None = None, *, timeout_ms: int = 60000):
    """Open the console at ``url`` (through its token page when ``token``), start a run at level 0
    (every subtask manual) and return the teleop widget's frame once it is up and ready."""
    pg.goto(url + "/")
    if token:  # the console's token page; the widget's own calls must carry the token too
        pg.fill("#tok", token)
        pg.click("button[type='submit']")
    pg.wait_for_selector("body[data-ready='1']", timeout=timeout_ms)
    pg.click("a[data-page='run']")
    pg.wait_for_selector("#btn-start:not([disabled])", timeout=10000)
    pg.eval_on_selector("#al-slider", "el => { el.value = '0'; }")
    pg.click("#btn-start")
    pg.wait_for_selector("#teleop-slot[data-active='1'] iframe#teleop-frame", timeout=2 * timeout_ms)
    frame = pg.frame_locator("#teleop-frame")
    frame.locator("body[data-ready='1']").wait_for(timeout=timeout_ms)
    return frame


def stop_run(pg, errors: list[str], *, timeout_ms: int = 60000) -> None:
    """Press Stop, wait until the teleop slot is cleared, and check the page raised no errors."""
    pg.click("#btn-stop")
    pg.wait_for_selector("#teleop-slot[data-active='0']", timeout=timeout_ms)
    assert not errors, errors
