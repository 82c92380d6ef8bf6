domain: MeetingRoom
description: A conference room - a long table with chairs around it and a screen or whiteboard; meetings happen here.
style: office
room:
  width: [6.0, 8.0]
  depth: [4.5, 6.0]
  height: [2.7, 3.0]
  wall_palette: walls_office_painted
  floor_palette: floor_carpet_warm
  floor_material: carpet
  doors: [1, 1]
  windows: [1, 3]
furniture:
  - {kind: conference_table, count: [1, 1], place: center}
  - {kind: office_chair, count: [6, 10], place: around, target: conference_table}
  - {kind: screen, count: [0, 1], place: wall}
  - {kind: whiteboard, count: [0, 1], place: wall}
  - {kind: cabinet, count: [0, 1], place: wall}
  - {kind: plant, count: [0, 2], place: corner}
population:
  adults: [0, 8]
  children: [0, 0]
  dogs: [0, 0]
  cats: [0, 0]
  group: {prob: 0.2, size: [3, 4], radius: [0.5, 0.8], formation: [circle, semicircle]}
  seated: 0.75
  clothes_palette: clothes_office
robot:
  model: pepper
  placement: {near_human: 0.4, in_group: 0.1, facing_group: 0.15, behind_human: 0.1, free: 0.25}
  distance: [0.5, 4.5]
music: 0.0
camera:
  height: [2.4, 2.8]
  fovy: [54, 62]
  pitch: [28, 38]
  jitter: 0.2
  mount: corner
lighting:
  ambient: [0.45, 0.6]
  sun: [0.8, 1.6]
  color_temperature: [3200, 4800]
  lamps: [1, 3]
# The camera (docs/look.md, "A domain's look"): fitted on seeds other than 71 so that the domain's frames
# have the real datasets' pixel mean and SD per channel.
look: {exposure: 0.2, white_balance: 4700, contrast: 1}
norms:
  offsets: {Vaccum Cleaning: -0.28, Mopping the Floor: -0.19, Carry Warm Food: -0.62, Carry Cold Food: -0.54, Carry Drinks: -0.71, Carry Small Objects: -0.56, Carry Large Objects: -0.15, Cleaning: -0.56, Starting a conversation: -0.06}
  terms:
    - {action: Vaccum Cleaning, feature: meeting, coef: -0.8}
    - {action: Mopping the Floor, feature: meeting, coef: -0.6}
    - {action: Starting a conversation, feature: meeting, coef: -0.7}
    - {action: Carry Drinks, feature: meeting, coef: 0.3}
