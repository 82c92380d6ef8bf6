domain: Lobby
description: A building lobby - a reception desk, sofas and benches, plants, people arriving and waiting in groups.
style: office
room: {width: [10.0, 14.0], depth: [7.0, 10.0], height: [3.2, 4.0], wall_palette: walls_corridor, floor_palette: floor_concrete, floor_material: concrete, doors: [2, 3], windows: [2, 5]}
furniture:
  - {kind: reception_desk, count: [1, 1], place: wall}
  - {kind: sofa, count: [1, 2], place: anywhere, palette: leather}
  - {kind: coffee_table, count: [0, 1], place: center}
  - {kind: bench, count: [0, 2], place: wall}
  - {kind: plant, count: [2, 4], place: corner}
  - {kind: notice_board, count: [0, 2], place: wall}
population:
  adults: [0, 10]
  children: [0, 2]
  dogs: [0, 1]
  cats: [0, 0]
  group: {prob: 0.4, size: [3, 5], radius: [0.55, 1.0], formation: [circle, semicircle]}
  seated: 0.3
robot: {model: pepper, placement: {near_human: 0.35, in_group: 0.1, facing_group: 0.2, behind_human: 0.1, free: 0.25}, distance: [0.5, 7.0]}
music: 0.1
camera: {height: [3.0, 3.6], fovy: [56, 64], pitch: [24, 32], jitter: 0.25, mount: corner}
lighting: {ambient: [0.45, 0.6], sun: [1.5, 2.5], color_temperature: [4500, 6500], lamps: [2, 4]}
norms:
  offsets: {Starting a conversation: 0.3, Carry Large Objects: 0.1, Mopping the Floor: -0.2}
  terms:
    - {action: Mopping the Floor, feature: people per 10 m2, coef: -0.3}
    - {action: Starting a conversation, feature: "Robot facing group?", coef: 0.2}
