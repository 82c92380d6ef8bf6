domain: BigOffice-3
description: A second open-plan office with a different layout - long single rows of desks along the walls, a lounge corner with a sofa, and a wide open aisle.
style: office
room:
  width: [11.0, 15.0]
  depth: [7.0, 9.0]
  height: [2.8, 3.3]
  wall_palette: walls_office_painted
  floor_palette: floor_carpet_warm
  floor_material: carpet
  doors: [1, 2]
  windows: [3, 5]
furniture:
  - {kind: desk, count: [3, 6], place: wall}
  - {kind: office_chair, count: [1, 1], place: front, target: desk}
  - {kind: desk, count: [2, 4], place: cluster}
  - {kind: sofa, count: [0, 1], place: corner, palette: office_chair}
  - {kind: coffee_table, count: [0, 1], place: anywhere, palette: office_white}
  - {kind: whiteboard, count: [0, 1], place: wall}
  - {kind: plant, count: [2, 4], place: anywhere}
  - {kind: cabinet, count: [1, 2], place: wall}
population:
  adults: [1, 9]
  children: [0, 0]
  dogs: [0, 1]
  cats: [0, 0]
  group: {prob: 0.35, size: [3, 5], radius: [0.55, 1.0], formation: [circle]}
  seated: 0.45
  clothes_palette: clothes_office
robot:
  model: pepper
  placement: {near_human: 0.35, in_group: 0.1, facing_group: 0.2, behind_human: 0.1, free: 0.25}
  distance: [0.5, 6.0]
music: 0.05
camera:
  height: [2.7, 3.1]
  fovy: [56, 64]
  pitch: [22, 30]
  jitter: 0.25
  mount: corner
lighting:
  ambient: [0.5, 0.65]
  sun: [1.2, 2.0]
  color_temperature: [3500, 5000]
  lamps: [2, 4]
# The camera (docs/look.md, "A domain's look"): fitted on seeds other than 71 so that the domain's frames
# have the real datasets' pixel mean and SD per channel.
look: {exposure: 0, white_balance: 5000, contrast: 1}
norms:
  offsets: {Vaccum Cleaning: -0.01, Mopping the Floor: -0.11, Carry Warm Food: -0.26, Carry Cold Food: -0.18, Carry Drinks: -0.17, Carry Small Objects: -0.18, Carry Large Objects: 0.11, Cleaning: -0.22, Starting a conversation: -0.11}
  terms:
    - {action: Carry Large Objects, feature: people per 10 m2, coef: -0.15}
