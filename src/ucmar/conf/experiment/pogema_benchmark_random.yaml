# @package _global_
# Training under the POGEMA benchmark's protocol (issue 11): on_target="nothing" (an agent
# stays on the map after reaching its goal; an episode succeeds when all agents stand on
# their goals at once), 128 steps, soft collisions, random maps drawn as the benchmark's
# generator draws them (17-21 cells a side, density 0.1-0.3, padded with obstacles to
# 21x21; ucmar.envs.maps.benchmark_ranges), 32 agents (the policy is shared by all agents,
# so it runs at any count: evaluate at 8, 32 and 64 with env.num_agents=...).
# ucmar is the strategy; comm=none and the others override it. The guidance channels
# (env.observation=guided, DHC/DCC's, which the benchmark's learned methods use too);
# env.observation=pogema gives back the paper's observation.
# PogemaAgent builds the channels inside plain pogema_v0 (docs/deployment.md).
#
# Training is behaviour cloning of LaCAM (algo.imitation.expert=lacam, ucmar.envs.lacam;
# beyond the paper; docs/results.md, "Scale"): 1000 planner-solved episodes at 32 agents
# and 1000 at 64 (algo.imitation.agents, as MAPF-GPT mixes counts), 8 epochs over both, no
# PPO after it (algo.total_frames=0: plain PPO undid the cloned coordination; with
# algo.beta_clone=1.0, a KL term to the clone, it keeps it but does not improve on it).
# LaCAM solves every 64-agent instance measured where prioritised planning solves 0.6. On
# 128 report maps (3 seeds) the mixed counts beat 32-agent demonstrations alone at 32 and
# 64 agents, and a round of data aggregation on top added nothing (algo.imitation.rounds=1:
# the student plays 64 episodes at 64 agents, LaCAM labels every 4th state it reached, 2
# more epochs over all the data). The messages carry the sender's offset
# (comm.relative_position=5) and ucmar reads every agent within its radius
# (comm.selector.top_k=null); both moot for comm=none. The presets of before:
# "algo.imitation.agents=[32]" algo.imitation.rounds=1 (32-agent demonstrations and the
# round); algo.imitation.expert=prioritised "algo.imitation.agents=[32]" (the first clone);
# PPO: algo.imitation.episodes=0 algo.total_frames=100000 comm.relative_position=null
# comm.selector.top_k=4.
defaults:
  - override /comm: ucmar
env:
  observation: guided
  family: benchmark_random
  size: null
  num_agents: 32
  max_steps: 128
  on_target: nothing
  collision_system: soft
comm:
  relative_position: 5
  selector:
    top_k: null
algo:
  rollout_steps: 128
  num_envs: 8
  total_frames: 0
  imitation:
    episodes: 1000
    epochs: 8
    expert: lacam
    agents: [32, 64]
    round_agents: [64]  # with algo.imitation.rounds=1: the round measured (64 agents only)
