"""The logger backend check: a missing tensorboard is refused before any work."""

import sys

import pytest

from ucmar.config import ConfigError, LoggerConfig
from ucmar.training.logging import check_backend


def test_tensorboard_without_its_package_names_the_other_backends(monkeypatch):
    monkeypatch.setitem(sys.modules, "tensorboard", None)  # import tensorboard -> ImportError
    with pytest.raises(ConfigError) as info:
        check_backend(LoggerConfig(backend="tensorboard"))
    assert str(info.value) == ("logger.backend='tensorboard' needs the tensorboard package "
                               "(pip install tensorboard); valid choices without it: "
                               "csv, wandb, none")
    check_backend(LoggerConfig(backend="csv"))  # the others need nothing: no error
