"""Browser-test helpers that test modules import directly (the ``ui`` fixture offers
them too)."""

from __future__ import annotations

from typing import Any


def pick_option(page: Any, handle: Any, option: str, tries: int = 3) -> None:
    """Pick ``option`` of a viser dropdown with the mouse: open it, wait until the option
    shows, click it. A panel sync from the server (new option labels) can re-render the
    list while it opens, and the option is then never visible: open it again."""
    from playwright.sync_api import Error as PlaywrightError

    item = page.get_by_role("option", name=option, exact=True)
    for attempt in range(tries):
        page.locator(f'[id="{handle._impl.uuid}"]').click(force=True)
        try:
            item.wait_for(state="visible", timeout=5000)
            item.click(force=True, timeout=5000)
            return
        except PlaywrightError:
            if attempt == tries - 1:
                raise
            page.keyboard.press("Escape")
            page.wait_for_timeout(300)
