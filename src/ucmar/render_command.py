"""The command that draws a map instance or animates a checkpoint on one.

``python -m ucmar.envs.render FAMILY [--agents N] [--seed S] [--size W] [--out PATH]
[--checkpoint C [--frames F] [--sample]] [key=value ...]`` (``python -m
ucmar.render_command`` is the same command): without ``--checkpoint`` a PNG of one
instance (:func:`ucmar.envs.render.render_map_instance`), with it a GIF of checkpoint
``C``'s actor on that instance (:func:`ucmar.integrations.run_outputs.animate_policy`), the
policy loaded and checked by :func:`ucmar.checkpoint_evaluation.load_for_evaluation`.

It lives here, beside :mod:`ucmar.checkpoint_evaluation`, and not in
:mod:`ucmar.envs.render`, because loading a checkpoint needs the strategy registry and the
training checkpoint format, layers above ``envs`` (docs/architecture.md, Layering).
"""

from __future__ import annotations

import yaml

from ucmar.checkpoint_evaluation import load_for_evaluation
from ucmar.cli import ArgumentParser, command
from ucmar.envs.maps import generate
from ucmar.envs.pogema import PogemaEnv
from ucmar.envs.render import MAX_FRAMES, render_map_instance
from ucmar.integrations.run_outputs import animate_policy


def main(argv=None) -> None:
    """``python -m ucmar.envs.render FAMILY [--agents N] [--seed S] [--out PNG] [k=v ...]``:
    draw one instance of a map family (options as ``key=value``, e.g. ``density=0.2``);
    with ``--checkpoint C`` animate checkpoint C's actor on that instance (a GIF, see
    "Animated episodes" in the module docstring)."""
    parser = ArgumentParser(prog="python -m ucmar.envs.render",
                            description=main.__doc__.splitlines()[0])
    parser.add_argument("family")
    parser.add_argument("--agents", type=int, default=8)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--size", type=int, default=None)
    parser.add_argument("--out", default=None, help="default: <family>.png (.gif with --checkpoint)")
    parser.add_argument("--checkpoint", default=None,
                        help="animate this checkpoint's actor on the instance")
    parser.add_argument("--frames", type=int, default=None, help="at most this many frames")
    parser.add_argument("--sample", action="store_true", help="sampled, not greedy, actions")
    parser.add_argument("options", nargs="*", help="generator options as key=value")
    args = parser.parse_intermixed_args(argv)
    options = {}
    for option in args.options:
        key, sep, text = option.partition("=")
        if not sep or not key:
            raise ValueError(f"option {option!r} is not valid; expected key=value "
                             "(e.g. density=0.2)")
        try:
            options[key] = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ValueError(f"option {option!r}: the value does not parse ({exc})") from exc
    inst = generate(args.family, args.agents, seed=args.seed, size=args.size, **options)
    if args.checkpoint is not None:
        out = args.out or f"{args.family}.gif"
        frames = _animate_checkpoint(args, inst, options, out)
        print(f"{out} ({frames} frames)")
        return
    out = args.out or f"{args.family}.png"
    render_map_instance(inst, out, title=f"{inst.name} ({inst.height}x{inst.width})")
    print(out)


def _animate_checkpoint(args, inst, options, out) -> int:
    """The GIF of ``--checkpoint``'s actor on ``inst`` under the checkpoint's env rules
    (horizon, on-target and collision rules, view radius and observation kind)."""
    _, trained, _, policy = load_for_evaluation(args.checkpoint)
    e = trained.env
    env = PogemaEnv(args.family, inst.num_agents, size=args.size, seed=args.seed,
                    max_steps=e.max_steps, on_target=e.on_target,
                    collision_system=e.collision_system, obs_radius=e.obs_radius,
                    observation=e.observation, batch_size=1, split="eval", **options)
    env.core.fix_instances([inst])
    frames = min(args.frames or MAX_FRAMES, e.max_steps + 1)
    return animate_policy(policy, env, out, greedy=not args.sample, seed=args.seed,
                          max_frames=frames, title=f"{trained.comm.name} on {inst.name}")


if __name__ == "__main__":
    command(main, bad_input=(ValueError,))  # one line and exit 2 for a bad argument
