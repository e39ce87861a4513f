# Example maps for ucmar.envs.maps.loader, in the POGEMA benchmark's maps.yaml format:
# map name -> map string ('.' free, '#' obstacle, 'a'-'z' starts with 'A'-'Z' their
# goals, '@' / '$' start / goal pools, '!' free but outside the pools).
room-8x8: |-
  ........
  ..##....
  ..#.....
  ........
  .....#..
  ...###..
  ........
  ........
swap-5x7: |-
  #######
  #a...B#
  ##.#.##
  #b...A#
  #######
pools-5x9: |-
  @@.....$$
  @@.##..$$
  @@..#..$$
  @@.##..$$
  @@.....$$
