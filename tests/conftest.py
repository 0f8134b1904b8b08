"""Shared test set-up: every test gets its own, empty model store (``RATHEAL_HOME``)."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _isolated_model_store(tmp_path_factory, monkeypatch):
    """No test reads or writes the user's model store (~/.local/share/ratheal)."""
    monkeypatch.setenv("RATHEAL_HOME", str(tmp_path_factory.mktemp("ratheal-home")))
