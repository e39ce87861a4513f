"""The values that another value decides where the config leaves them null: the recurrent
cell a policy gets (:func:`recurrent_cell`) and the discount of the reward shaping
(:func:`resolve_shaping_gamma`). :func:`~ucmar.config.to_dataclass` applies both."""

from __future__ import annotations

from dataclasses import replace

from ucmar.config.schema import CommConfig, ExperimentConfig, ModelConfig


def recurrent_cell(comm: CommConfig, model: ModelConfig) -> str | None:
    """The recurrent core a policy gets: ``model.recurrent``, or where that is null the
    strategy's own ``comm.core`` (``ic3net_rnn``: lstm, ``tarmac_rnn``: gru); None for a
    feed-forward policy."""
    return model.recurrent if model.recurrent is not None else comm.core


def resolve_recurrent_cell(cfg: ExperimentConfig) -> ExperimentConfig:
    """``cfg`` with ``model.recurrent`` set to :func:`recurrent_cell` (a copy; ``cfg``
    itself if nothing changes), so that the config a run writes names its core."""
    cell = recurrent_cell(cfg.comm, cfg.model)
    if cell == cfg.model.recurrent:
        return cfg
    return replace(cfg, model=replace(cfg.model, recurrent=cell))


def resolve_shaping_gamma(cfg: ExperimentConfig) -> ExperimentConfig:
    """``cfg`` with ``env.reward.gamma=null`` replaced by ``algo.gamma`` (a copy; ``cfg``
    itself if there is nothing to fill): potential-based shaping must use the learner's
    discount to leave the optimal policy unchanged (Ng et al., 1999)."""
    if cfg.env.reward.gamma is not None:
        return cfg
    reward = replace(cfg.env.reward, gamma=cfg.algo.gamma)
    return replace(cfg, env=replace(cfg.env, reward=reward))
