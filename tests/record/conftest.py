"""Fixtures for the recording tests (the sessions themselves: :mod:`tests.record.sessions`)."""

from __future__ import annotations

import pytest

from tests.record.sessions import Session, record_world


@pytest.fixture(scope="session")
def session(tmp_path_factory) -> Session:
    """One recorded session shared by the read-only tests: a mid-session tissue change at tick 250."""
    path = tmp_path_factory.mktemp("rec") / "session.mcap"
    return record_world(path, patches={250: {"tissue": {"stiffness_n_per_m": 900.0}}})
