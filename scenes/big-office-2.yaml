domain: BigOffice-2
description: An open-plan office with rows of desk clusters, monitors and office chairs (OfficeDB's first big office).
style: office
room:
  width: [10.0, 14.0]
  depth: [8.0, 11.0]
  height: [2.8, 3.2]
  wall_palette: walls_office_painted
  floor_palette: floor_wood
  floor_material: wood
  doors: [1, 2]
  windows: [2, 4]
furniture:
  - {kind: desk, count: [6, 12], place: cluster}
  - {kind: office_chair, count: [1, 1], place: front, target: desk}
  - {kind: cabinet, count: [1, 3], place: wall}
  - {kind: plant, count: [1, 3], place: corner}
  - {kind: shelf, count: [0, 2], place: wall, palette: office_grey}
population:
  adults: [1, 8]
  children: [0, 0]
  dogs: [0, 0]
  cats: [0, 0]
  group: {prob: 0.3, size: [3, 4], radius: [0.55, 0.9], formation: [circle, semicircle]}
  seated: 0.6
  clothes_palette: clothes_office
robot:
  model: pepper
  placement: {near_human: 0.4, in_group: 0.1, facing_group: 0.15, behind_human: 0.1, free: 0.25}
  distance: [0.5, 6.0]
music: 0.05
camera:
  height: [2.6, 3.0]
  fovy: [54, 62]
  pitch: [24, 32]
  jitter: 0.25
  mount: corner
lighting:
  ambient: [0.45, 0.6]
  sun: [1.0, 1.8]
  color_temperature: [3200, 4800]
  lamps: [2, 4]
# The camera (docs/look.md, "A domain's look"): fitted on seeds other than 71 so that the domain's frames
# have the real datasets' pixel mean and SD per channel.
look: {exposure: -0.1, white_balance: 3600, contrast: 1.15}
norms:
  offsets: {Vaccum Cleaning: -0.21, Mopping the Floor: -0.41, Carry Warm Food: -0.37, Carry Cold Food: -0.28, Carry Drinks: -0.32, Carry Small Objects: -0.25, Carry Large Objects: -0.12, Cleaning: -0.38, Starting a conversation: -0.22}
  terms:
    - {action: Vaccum Cleaning, feature: seated people, coef: -0.08}
    - {action: Starting a conversation, feature: seated people, coef: -0.05}
