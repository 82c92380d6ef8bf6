domain: Library
description: A library - tall bookcases along the walls and in rows, reading tables, quiet readers.
style: office
room: {width: [8.0, 12.0], depth: [6.0, 9.0], height: [3.0, 3.5], wall_palette: walls_home, floor_palette: floor_carpet_office, floor_material: carpet, doors: [1, 2], windows: [1, 3]}
furniture:
  - {kind: bookcase, count: [3, 6], place: wall}
  - {kind: bookcase, count: [1, 3], place: anywhere}
  - {kind: dining_table, count: [1, 2], place: anywhere, palette: wood_dark}
  - {kind: chair, count: [2, 4], place: around, target: dining_table}
  - {kind: armchair, count: [0, 2], place: corner}
population:
  adults: [0, 6]
  children: [0, 2]
  dogs: [0, 0]
  cats: [0, 0]
  group: {prob: 0.1, size: [3, 3], radius: [0.5, 0.7], formation: [circle]}
  seated: 0.65
robot: {model: pepper, placement: {near_human: 0.4, in_group: 0.05, facing_group: 0.15, behind_human: 0.15, free: 0.25}, distance: [0.4, 5.0]}
music: 0.0
camera: {height: [2.6, 3.0], fovy: [54, 62], pitch: [26, 34], jitter: 0.2, mount: corner}
lighting: {ambient: [0.35, 0.5], sun: [0.8, 1.5], color_temperature: [3000, 4500], lamps: [2, 4]}
norms:
  offsets: {Vaccum Cleaning: -0.7, Mopping the Floor: -0.4, Starting a conversation: -0.6, Carry Large Objects: -0.2}
  terms:
    - {action: Starting a conversation, feature: seated people, coef: -0.1}
