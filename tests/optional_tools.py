"""Optional toolchains in the tests: a test that needs one skips, with the reason and how to
get it, where it is absent; where CI requires it (``CI=true`` or ``FFB_REQUIRE_WIN64=1``) it
fails instead, so that a CI machine lacking a tool cannot pass by skipping."""

from __future__ import annotations

import os

import pytest

#: Environment variables that make the optional toolchains required.
REQUIRED_BY = ("CI", "FFB_REQUIRE_WIN64")


def required() -> bool:
    """Whether the optional toolchains are required (CI)."""
    return (os.environ.get("CI", "").lower() in ("true", "1", "yes")
            or os.environ.get("FFB_REQUIRE_WIN64", "") not in ("", "0"))


def need(available: bool, what: str, how: str) -> None:
    """Skip the calling test unless ``available``; under CI (:func:`required`) fail instead.

    ``what`` names the missing tool, ``how`` says how to get it.
    """
    if available:
        return
    if required():
        pytest.fail(f"{what} is missing and CI requires it (CI=true or FFB_REQUIRE_WIN64=1): "
                    f"{how}", pytrace=False)
    pytest.skip(f"{what} not available: {how}")
