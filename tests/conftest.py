"""Test configuration: tests run from the repository root so example paths resolve."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(autouse=True, scope="session")
def _run_from_repository_root():
    old = os.getcwd()
    os.chdir(ROOT)
    yield
    os.chdir(old)
