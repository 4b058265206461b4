"""Fixtures of the browser tests: one real ``workbench serve`` subprocess and one headless Debian
Chromium for the whole run, a fresh browser context and tab per test.

Without Playwright or Chromium the tests fail when ``CI=true`` and are skipped otherwise.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from typing import Any

import pytest
from browser_driver import (
    ACTION_TIMEOUT,
    RESUME_GRACE,
    VIEWPORT,
    BrowserUnavailable,
    WorkbenchPage,
    WorkbenchServer,
    find_chromium,
    launch_chromium,
    require_playwright,
)


def _unavailable(reason: str) -> None:
    if os.environ.get("CI", "").lower() == "true":
        pytest.fail(f"browser tests cannot run in CI: {reason}", pytrace=False)
    pytest.skip(reason)


@pytest.fixture(scope="session")
def chromium_executable() -> str:
    """Path of the Debian Chromium binary (skip, or fail in CI, without it or Playwright)."""
    try:
        require_playwright()
        return find_chromium()
    except BrowserUnavailable as error:
        _unavailable(str(error))
        raise  # not reached


@pytest.fixture(scope="session")
def workbench_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[WorkbenchServer]:
    """A real ``workbench serve --host 127.0.0.1 --port <free>`` recording into a temp folder.

    Stopped with Ctrl-C (SIGINT) at the end; it must exit with code 0. A closed tab's session
    waits :data:`RESUME_GRACE` seconds for the tab to come back before it is closed.
    """
    server = WorkbenchServer(tmp_path_factory.mktemp("browser") / "sessions",
                             ["--resume-grace", str(RESUME_GRACE)]).start()
    try:
        yield server
    finally:
        code = server.stop()
    assert code == 0, f"workbench serve exited with {code}:\n" + "".join(server.output)


@pytest.fixture(scope="session")
def browser(chromium_executable: str) -> Iterator[Any]:
    """One headless Chromium for all browser tests."""
    sync_playwright = require_playwright()
    with sync_playwright() as playwright:
        browser = launch_chromium(playwright, chromium_executable)
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture
def open_tab(browser: Any, workbench_server: WorkbenchServer) -> Iterator[Any]:
    """``open_tab()`` opens the workbench in a new browser context (its own session); closed after
    the test, which fails if the page had an uncaught error."""
    tabs: list[WorkbenchPage] = []

    def open_() -> WorkbenchPage:
        context = browser.new_context(viewport=VIEWPORT)
        context.set_default_timeout(ACTION_TIMEOUT * 1000)  # software WebGL on a busy machine
        tabs.append(WorkbenchPage(context.new_page(), workbench_server))
        return tabs[-1].open()

    yield open_
    for tab in tabs:
        tab.page.context.close()
    errors = [error for tab in tabs for error in tab.page_errors]
    assert not errors, f"uncaught errors in the page: {errors}"


@pytest.fixture
def tab(open_tab: Any) -> WorkbenchPage:
    """The workbench open in a fresh tab, connected, panels and plots shown."""
    return open_tab()
