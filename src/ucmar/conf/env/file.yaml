# Maps from a POGEMA-benchmark-style maps.yaml (name -> map string), or one map string:
#   env=file env.map_options.path=maps.yaml env.map_options.map_name=NAME
# Without a path, the small example maps shipped with ucmar are used.
# Merged onto EnvConfig's defaults (ucmar/config/schema.py): only what differs is written.
family: file
num_agents: 4
size: null
map_options: {path: null, map_name: room-8x8}
