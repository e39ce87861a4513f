# One-cell corridors with dead ends and some loops (ucmar.envs.maps.mazes).
# Merged onto EnvConfig's defaults (ucmar/config/schema.py): only what differs is written.
family: mazes
size: 13
