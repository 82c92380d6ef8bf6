domain: Home
description: A living room (MannersDB+'s home scenes) with a sofa, armchairs, a TV, a rug, shelves, plants and a dining corner.
style: home
room:
  width: [6.0, 8.0]
  depth: [5.0, 6.5]
  height: [2.6, 2.8]
  wall_palette: walls_home
  floor_palette: floor_wood
  floor_material: wood
  doors: [1, 2]
  windows: [1, 3]
furniture:
  - {kind: sofa, count: [1, 1], place: wall}
  - {kind: tv_stand, count: [1, 1], place: wall}
  - {kind: rug, count: [1, 1], place: floor}
  - {kind: coffee_table, count: [1, 1], place: center}
  - {kind: armchair, count: [1, 2], place: anywhere}
  - {kind: shelf, count: [1, 2], place: wall}
  - {kind: plant, count: [1, 3], place: corner}
  - {kind: floor_lamp, count: [0, 1], place: corner}
  - {kind: dining_table, count: [0, 1], place: anywhere}
  - {kind: chair, count: [2, 4], place: around, target: dining_table}
population:
  adults: [0, 5]
  children: [0, 2]
  dogs: [0, 1]
  cats: [0, 1]
  group: {prob: 0.35, size: [3, 5], radius: [0.5, 1.0], formation: [circle, semicircle]}
  seated: 0.45
  clothes_palette: clothes_casual
robot:
  model: pepper
  placement: {near_human: 0.35, in_group: 0.15, facing_group: 0.15, behind_human: 0.1, free: 0.25}
  distance: [0.4, 5.0]
music: 0.15
camera:
  height: [2.3, 2.6]
  fovy: [52, 60]
  pitch: [26, 36]
  jitter: 0.2
  mount: corner
lighting:
  ambient: [0.3, 0.45]
  sun: [1.2, 2.2]
  color_temperature: [2800, 4500]
  lamps: [1, 2]
# The camera (docs/look.md, "A domain's look"): fitted on seeds other than 71 so that the domain's frames
# have the real datasets' pixel mean and SD per channel.
look: {exposure: 0.2, white_balance: 4600, contrast: 1}
norms:
  offsets: {}
  terms: []
