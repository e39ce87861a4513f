# @package _global_
# The README's main job: ucmar on the default env (8 agents, 12x12 Random, 64 steps), trained
# in a few minutes by behaviour cloning of prioritised planning (algo.imitation, beyond the
# paper), with the guidance channels (env.observation=guided) and messages that carry the
# sender's offset from every agent within the radius (comm.relative_position=5,
# comm.selector.top_k=null; beyond the paper). What it reaches beside A*: docs/results.md.
# The paper's own configuration is the run without this preset: python -m ucmar.run
defaults:
  - override /comm: ucmar
env:
  observation: guided
comm:
  relative_position: 5
  selector:
    top_k: null
algo:
  total_frames: 0
  imitation:
    episodes: 2000
    epochs: 8
# sampled from softmax(logits / 1.5): a cloned policy deadlocks less with more random
# tie-breaking. Chosen on the validation instances (eval.seed=1, 64 episodes), 1000
# demonstrations: SR 0.988 / ES 0.953 at T=1.5 and 2.0, 0.953 / 0.844 at T=1, 0.922 / 0.750
# at T=0.5 (A* 0.984 / 0.953); 2000 demonstrations, 10 epochs, T=1.5: 0.996 / 0.984.
eval:
  temperature: 1.5
