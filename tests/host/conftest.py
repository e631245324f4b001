"""Shared helpers of the host-package tests (stickslip must be installed:
`pip install --no-build-isolation -e host`)."""

from __future__ import annotations

import pytest

PRECISIONS = ("float", "double")


@pytest.fixture(params=PRECISIONS)
def precision(request: pytest.FixtureRequest) -> str:
    return str(request.param)
