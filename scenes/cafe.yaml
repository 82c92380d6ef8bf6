domain: Cafe
description: A cafe - small round tables with chairs, a counter, people chatting in groups; music often plays.
style: office
room: {width: [7.0, 10.0], depth: [5.0, 7.0], height: [2.8, 3.2], wall_palette: walls_home, floor_palette: floor_wood, floor_material: wood, doors: [1, 2], windows: [2, 4]}
furniture:
  - {kind: kitchen_counter, count: [1, 1], place: wall, palette: wood_dark}
  - {kind: round_table, count: [3, 6], place: anywhere}
  - {kind: chair, count: [2, 3], place: around, target: round_table}
  - {kind: plant, count: [1, 3], place: corner}
population:
  adults: [1, 9]
  children: [0, 1]
  dogs: [0, 1]
  cats: [0, 0]
  group: {prob: 0.45, size: [3, 4], radius: [0.5, 0.8], formation: [circle, semicircle]}
  seated: 0.6
robot: {model: pepper, placement: {near_human: 0.35, in_group: 0.1, facing_group: 0.2, behind_human: 0.1, free: 0.25}, distance: [0.4, 5.0]}
music: 0.6
camera: {height: [2.5, 2.9], fovy: [54, 62], pitch: [26, 34], jitter: 0.2, mount: corner}
lighting: {ambient: [0.3, 0.45], sun: [1.0, 2.0], color_temperature: [2700, 4000], lamps: [2, 4]}
norms:
  offsets: {Carry Drinks: 0.5, Carry Warm Food: 0.4, Carry Cold Food: 0.4, Vaccum Cleaning: -0.5, Starting a conversation: 0.2}
  terms:
    - {action: Vaccum Cleaning, feature: people per 10 m2, coef: -0.3}
