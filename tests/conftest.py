"""Fixtures shared by the test modules."""

from __future__ import annotations

import pytest


@pytest.fixture
def conn(app):
    """A websocket client of the requesting module's ``app`` fixture (a running WorkbenchApp)
    and its server-side view, closed after the test."""
    from test_server import Connection

    connection = Connection(app)
    yield connection
    connection.close()
