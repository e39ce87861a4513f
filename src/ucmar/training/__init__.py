"""Training: the loop (:mod:`~ucmar.training.loop`), advantages, checkpoints and logging.

Import from the submodules, e.g. ``from ucmar.training.loop import train``; this package
imports nothing itself, so that importing ``ucmar.training.checkpoint`` stays light.
"""
