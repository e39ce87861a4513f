# Shelf blocks and corridors, starts in the side margins, goals beside shelves
# (ucmar.envs.maps.warehouse). The size follows from the shelf options/preset.
# Merged onto EnvConfig's defaults (ucmar/config/schema.py): only what differs is written.
family: warehouse
size: null
map_options: {preset: medium}  # 10x20; preset=default is the benchmark's 33x46
