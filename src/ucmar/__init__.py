"""ucmar: uncertainty-guided selective communication for cooperative MARL, as TorchRL parts."""

__version__ = "0.1.0"
