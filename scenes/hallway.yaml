domain: Hallway
description: A long narrow corridor with doors along it, benches and notice boards; people pass through.
style: office
room:
  width: [12.0, 18.0]
  depth: [2.4, 3.2]
  height: [2.6, 3.0]
  wall_palette: walls_corridor_painted
  floor_palette: floor_wood
  floor_material: wood
  doors: [3, 6]
  windows: [0, 2]
furniture:
  - {kind: bench, count: [1, 2], place: row}
  - {kind: notice_board, count: [1, 3], place: row}
  - {kind: plant, count: [0, 2], place: row}
  - {kind: cabinet, count: [0, 1], place: row, palette: office_grey}
population:
  adults: [0, 6]
  children: [0, 0]
  dogs: [0, 0]
  cats: [0, 0]
  group: {prob: 0.2, size: [3, 3], radius: [0.5, 0.7], formation: [semicircle, circle]}
  seated: 0.25
  clothes_palette: clothes_office
robot:
  model: pepper
  placement: {near_human: 0.4, in_group: 0.05, facing_group: 0.15, behind_human: 0.15, free: 0.25}
  distance: [0.5, 7.0]
music: 0.0
camera:
  height: [2.3, 2.6]
  fovy: [50, 58]
  pitch: [18, 26]
  jitter: 0.15
  mount: end
lighting:
  ambient: [0.4, 0.55]
  sun: [0.6, 1.2]
  color_temperature: [3200, 4800]
  lamps: [2, 4]
# The camera (docs/look.md, "A domain's look"): fitted on seeds other than the check's (91) so that the domain's frames
# have the real datasets' pixel mean and SD per channel.
look: {exposure: -0.2, white_balance: 3700, contrast: 1.2}
norms:
  offsets: {Vaccum Cleaning: -0.56, Mopping the Floor: -0.64, Carry Warm Food: -0.44, Carry Cold Food: -0.34, Carry Drinks: -0.33, Carry Small Objects: -0.37, Carry Large Objects: -0.43, Cleaning: -0.66, Starting a conversation: -0.17}
  terms:
    - {action: Carry Large Objects, feature: people near robot, coef: -0.25}
    - {action: Mopping the Floor, feature: Number of people, coef: -0.05}
