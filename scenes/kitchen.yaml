domain: Kitchen
description: A home kitchen - counters along the walls, a fridge, a small table with chairs; food is carried here.
style: home
room: {width: [4.5, 6.0], depth: [3.5, 5.0], height: [2.5, 2.7], wall_palette: walls_home, floor_palette: floor_tiles, floor_material: tiles, doors: [1, 2], windows: [1, 2]}
furniture:
  - {kind: kitchen_counter, count: [1, 2], place: wall}
  - {kind: fridge, count: [1, 1], place: corner}
  - {kind: dining_table, count: [0, 1], place: center}
  - {kind: chair, count: [2, 4], place: around, target: dining_table}
  - {kind: plant, count: [0, 1], place: corner}
population:
  adults: [0, 4]
  children: [0, 2]
  dogs: [0, 1]
  cats: [0, 1]
  group: {prob: 0.2, size: [3, 4], radius: [0.5, 0.8], formation: [circle, semicircle]}
  seated: 0.5
robot: {model: pepper, placement: {near_human: 0.4, in_group: 0.1, facing_group: 0.15, behind_human: 0.1, free: 0.25}, distance: [0.4, 3.5]}
music: 0.2
camera: {height: [2.2, 2.5], fovy: [56, 64], pitch: [30, 40], jitter: 0.15, mount: corner}
lighting: {ambient: [0.35, 0.5], sun: [1.2, 2.2], color_temperature: [3000, 5000], lamps: [1, 2]}
norms:
  offsets: {Carry Warm Food: 0.3, Carry Cold Food: 0.3, Carry Drinks: 0.2, Mopping the Floor: 0.2, Carry Large Objects: -0.2}
  terms:
    - {action: Carry Warm Food, feature: Number of children, coef: -0.2}
