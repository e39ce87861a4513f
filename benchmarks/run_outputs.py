"""Time what every run writes after its evaluation: policy.pt2 and figures/episode.gif.

    python benchmarks/run_outputs.py [--strategy ucmar] [--agents 8] [--threads 1]

Builds the strategy's policy with the default model (untrained weights: the cost does not
depend on them), then times export_policy and animate_policy on a default Random env.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from ucmar.config import EnvConfig, ModelConfig
from ucmar.envs.factory import make_env_from_config
from ucmar.integrations.export import export_policy
from ucmar.integrations.run_outputs import animate_policy
from ucmar.strategies import build_policy, comm_preset


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--strategy", default="ucmar")
    parser.add_argument("--agents", type=int, default=8)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    env_cfg = EnvConfig(num_agents=args.agents)
    policy = build_policy(comm_preset(args.strategy), ModelConfig(), 2 * env_cfg.obs_radius + 1)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        export_policy(policy.parts, Path(tmp) / "policy.pt2")
        t1 = time.perf_counter()
        env = make_env_from_config(env_cfg, num_envs=1, seed=0, split="eval")
        frames = animate_policy(policy, env, Path(tmp) / "episode.gif")
        t2 = time.perf_counter()
        size = (Path(tmp) / "episode.gif").stat().st_size
    print(f"{args.strategy}, {args.agents} agents on {env_cfg.family} "
          f"(size {env_cfg.size}, max_steps {env_cfg.max_steps}), {args.threads} thread(s)")
    print(f"  export_policy:  {t1 - t0:.2f} s")
    print(f"  animate_policy: {t2 - t1:.2f} s for {frames} frames ({size / 1024:.0f} KiB)")


if __name__ == "__main__":
    main()
