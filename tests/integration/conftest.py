"""Both FMUs built once for the integration tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from orchestrator.runner import build_fmus_into


@pytest.fixture(scope="session")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return build_fmus_into(tmp_path_factory.mktemp("fmus"))
