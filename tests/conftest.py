"""Both FMUs built once per test session, fresh from this checkout (never from the user's build cache)."""

from __future__ import annotations

from pathlib import Path

import pytest

from orchestrator.runner import build_fmus_into


@pytest.fixture(scope="session")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """PumaPlant.fmu and NmtfController.fmu, built as ``nmtf build-fmus`` builds them: key -> .fmu path."""
    return build_fmus_into(tmp_path_factory.mktemp("fmus"))
