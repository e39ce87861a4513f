# One-cell corridors with dead ends and some loops (ucmar.envs.maps.mazes).
family: mazes
num_agents: 8
size: 13
max_steps: 64
on_target: finish
collision_system: priority
obs_radius: 5
reward: {goal: 1.0, step_cost: 0.0, shaping: 0.1, team: false, gamma: null}  # gamma null: algo.gamma
observation: pogema  # pogema (the paper's) | guided (+4 guidance channels, DHC/DCC)
map_options: {}
