"""Browser-test helpers that test modules import directly (the ``ui`` fixture offers
them too)."""

from __future__ import annotations

from typing import Any

from app.sandbox import viser_compat as compat


def pick_option(page: Any, handle: Any, option: str, tries: int = 3) -> None:
    """Pick ``option`` of a viser dropdown with the mouse: open the list, wait until the
    option shows (software WebGL at 1920 x 1080 can keep the page busy for seconds), click
    it, and wait until the list has closed, so that no open list covers the panel for the
    next click. A panel sync from the server (new option labels) can re-render the list
    while it opens, and the option then never shows: the list is closed and opened again."""
    from playwright.sync_api import Error as PlaywrightError

    item = page.get_by_role("option", name=option, exact=True)
    for attempt in range(tries):
        page.locator(f'[id="{compat.element_id(handle)}"]').click(force=True)
        try:
            item.wait_for(state="visible", timeout=30000)
            item.click(force=True, timeout=30000)
            item.wait_for(state="hidden", timeout=30000)  # the list closed
            return
        except PlaywrightError:
            if attempt == tries - 1:
                raise
            page.keyboard.press("Escape")
            item.wait_for(state="hidden", timeout=30000)
