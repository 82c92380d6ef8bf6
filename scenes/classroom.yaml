domain: Classroom
description: A classroom - rows of school desks and chairs facing a whiteboard, children seated, a teacher standing.
style: office
room: {width: [7.0, 9.0], depth: [6.0, 8.0], height: [2.8, 3.2], wall_palette: walls_office, floor_palette: floor_tiles, floor_material: tiles, doors: [1, 2], windows: [2, 4]}
furniture:
  - {kind: whiteboard, count: [1, 1], place: wall}
  - {kind: school_desk, count: [6, 12], place: cluster}
  - {kind: chair, count: [1, 1], place: front, target: school_desk}
  - {kind: desk, count: [1, 1], place: wall}
  - {kind: shelf, count: [0, 2], place: wall}
population:
  adults: [1, 2]
  children: [0, 10]
  dogs: [0, 0]
  cats: [0, 0]
  group: {prob: 0.2, size: [3, 4], radius: [0.5, 0.8], formation: [circle]}
  seated: 0.7
robot: {model: pepper, placement: {near_human: 0.4, in_group: 0.1, facing_group: 0.15, behind_human: 0.1, free: 0.25}, distance: [0.4, 5.0]}
music: 0.05
camera: {height: [2.6, 3.0], fovy: [54, 62], pitch: [26, 34], jitter: 0.2, mount: corner}
lighting: {ambient: [0.45, 0.6], sun: [1.2, 2.0], color_temperature: [4500, 6000], lamps: [2, 4]}
norms:
  offsets: {Vaccum Cleaning: -0.4, Mopping the Floor: -0.3, Starting a conversation: -0.2, Cleaning: 0.2}
  terms:
    - {action: Starting a conversation, feature: seated people, coef: -0.05}
    - {action: Carry Warm Food, feature: Number of children, coef: -0.05}
