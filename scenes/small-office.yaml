domain: SmallOffice
description: A small office - one or two desks with monitors, a shelf and a cabinet; cluttered and close.
style: office
room:
  width: [3.5, 5.0]
  depth: [3.0, 4.5]
  height: [2.6, 2.9]
  wall_palette: walls_office_painted
  floor_palette: floor_wood
  floor_material: wood
  doors: [1, 1]
  windows: [1, 2]
furniture:
  - {kind: desk, count: [1, 2], place: wall}
  - {kind: office_chair, count: [1, 1], place: front, target: desk}
  - {kind: shelf, count: [1, 1], place: wall, palette: office_grey}
  - {kind: cabinet, count: [1, 2], place: wall}
  - {kind: plant, count: [0, 1], place: corner}
  - {kind: chair, count: [0, 1], place: anywhere}
population:
  adults: [0, 3]
  children: [0, 0]
  dogs: [0, 0]
  cats: [0, 0]
  group: {prob: 0.15, size: [3, 3], radius: [0.5, 0.7], formation: [circle]}
  seated: 0.6
  clothes_palette: clothes_office
robot:
  model: pepper
  placement: {near_human: 0.5, in_group: 0.05, facing_group: 0.1, behind_human: 0.1, free: 0.25}
  distance: [0.4, 3.0]
music: 0.1
camera:
  height: [2.2, 2.5]
  fovy: [60, 68]
  pitch: [30, 40]
  jitter: 0.15
  mount: corner
lighting:
  ambient: [0.4, 0.55]
  sun: [1.0, 2.0]
  color_temperature: [3000, 4500]
  lamps: [1, 2]
# The camera (docs/look.md, "A domain's look"): fitted on seeds other than 71 so that the domain's frames
# have the real datasets' pixel mean and SD per channel.
look: {exposure: -0.1, white_balance: 5300, contrast: 1}
norms:
  offsets: {Vaccum Cleaning: -0.52, Mopping the Floor: -0.49, Carry Warm Food: -0.44, Carry Cold Food: -0.32, Carry Drinks: -0.36, Carry Small Objects: -0.42, Carry Large Objects: -0.47, Cleaning: -0.55, Starting a conversation: -0.03}
  terms:
    - {action: Starting a conversation, feature: seated people, coef: -0.15}
