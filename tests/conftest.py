"""Shared fixtures: configs shrunk so that a whole training run takes a second or two."""

import pytest
from helpers import tiny_config


@pytest.fixture
def tiny(tmp_path):
    def make(**sections):
        return tiny_config(sections.pop("run_dir", tmp_path / "run"), **sections)

    return make
