"""Shared fixtures: configs shrunk so that a whole training run takes a second or two."""

import os
from pathlib import Path

import pytest
from helpers import tiny_config


@pytest.fixture(autouse=True, scope="session")
def private_home(tmp_path_factory):
    """The tests write nothing outside their temporary folders: the home folder, under
    which the demonstration cache lives by default (``~/.cache/ucmar``), is a temporary one
    (matplotlib keeps its own folder, and so its font cache)."""
    real = Path.home()
    os.environ.setdefault("MPLCONFIGDIR", str(real / ".config" / "matplotlib"))
    old = os.environ.get("HOME")
    os.environ["HOME"] = str(tmp_path_factory.mktemp("home"))
    yield Path(os.environ["HOME"])
    if old is None:
        os.environ.pop("HOME", None)
    else:
        os.environ["HOME"] = old


@pytest.fixture
def tiny(tmp_path):
    def make(**sections):
        return tiny_config(sections.pop("run_dir", tmp_path / "run"), **sections)

    return make
