"""The tests import the installed distribution, not the checkout through sys.path."""

from __future__ import annotations

import importlib
import importlib.metadata
import json
import os
import sys
from pathlib import Path
from urllib.parse import unquote, urlparse

import pytest

DISTRIBUTION = "mlma-pick-to-bin"
PACKAGES = ("stack", "learned", "perception", "planner")


@pytest.fixture(scope="module")
def distribution():
    try:
        return importlib.metadata.distribution(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        pytest.fail(f"the distribution {DISTRIBUTION!r} is not installed; run `make install`")


def _package_directory(name: str) -> Path:
    return Path(importlib.import_module(name).__file__).resolve().parent


def test_the_distribution_provides_the_packages(distribution):
    top_level = set((distribution.read_text("top_level.txt") or "").split())
    assert set(PACKAGES) <= top_level


def test_the_packages_are_imported_from_the_distribution(distribution):
    direct_url = json.loads(distribution.read_text("direct_url.json") or "{}")
    if direct_url.get("dir_info", {}).get("editable"):
        # An editable install: the packages live in the source tree the install points at.
        source = Path(unquote(urlparse(direct_url["url"]).path)).resolve()
        for name in PACKAGES:
            assert _package_directory(name) == source / name, name
    else:
        # A regular install: the packages are files the distribution installed.
        files = {Path(distribution.locate_file(f)).resolve() for f in distribution.files or ()}
        for name in PACKAGES:
            assert _package_directory(name) / "__init__.py" in files, name


def test_the_checkout_is_not_on_sys_path():
    """`python -m pytest` (or a conftest) putting the checkout on sys.path would hide a package
    the install does not provide; the tests run through the installed `pytest` script."""
    checkout = Path(__file__).resolve().parents[1]
    entries = {Path(entry or os.getcwd()).resolve() for entry in sys.path}
    assert checkout not in entries
