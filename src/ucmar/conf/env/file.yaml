# Maps from a POGEMA-benchmark-style maps.yaml (name -> map string), or one map string:
#   env=file env.map_options.path=maps.yaml env.map_options.map_name=NAME
# Without a path, the small example maps shipped with ucmar are used.
family: file
num_agents: 4
size: null
max_steps: 64
on_target: finish
collision_system: priority
obs_radius: 5
reward: {goal: 1.0, step_cost: 0.0, shaping: 0.1, team: false, gamma: null}  # gamma null: algo.gamma
observation: pogema  # pogema (the paper's) | guided (+4 guidance channels, DHC/DCC)
map_options: {path: null, map_name: room-8x8}
