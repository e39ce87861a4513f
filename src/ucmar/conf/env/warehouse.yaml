# Shelf blocks and corridors, starts in the side margins, goals beside shelves
# (ucmar.envs.maps.warehouse). The size follows from the shelf options/preset.
family: warehouse
num_agents: 8
size: null
max_steps: 64
on_target: finish
collision_system: priority
obs_radius: 5
reward: {goal: 1.0, step_cost: 0.0, shaping: 0.1, team: false, gamma: null}  # gamma null: algo.gamma
observation: pogema  # pogema (the paper's) | guided (+4 guidance channels, DHC/DCC)
map_options: {preset: medium}  # 10x20; preset=default is the benchmark's 33x46
