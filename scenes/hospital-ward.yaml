domain: HospitalWard
description: A hospital ward - beds along the walls with patients lying or sitting, visitors, a nurse; clean and quiet.
style: office
room: {width: [7.0, 10.0], depth: [5.0, 7.0], height: [2.8, 3.1], wall_palette: walls_office, floor_palette: floor_tiles, floor_material: tiles, doors: [1, 1], windows: [1, 3]}
furniture:
  - {kind: bed, count: [2, 4], place: wall}
  - {kind: chair, count: [1, 1], place: front, target: bed}
  - {kind: cabinet, count: [1, 2], place: wall, palette: office_white}
population:
  adults: [1, 6]
  children: [0, 1]
  dogs: [0, 0]
  cats: [0, 0]
  group: {prob: 0.15, size: [3, 3], radius: [0.5, 0.7], formation: [semicircle]}
  seated: 0.6
robot: {model: pepper, placement: {near_human: 0.45, in_group: 0.05, facing_group: 0.15, behind_human: 0.1, free: 0.25}, distance: [0.4, 4.0]}
music: 0.0
camera: {height: [2.5, 2.9], fovy: [54, 62], pitch: [28, 36], jitter: 0.2, mount: corner}
lighting: {ambient: [0.5, 0.65], sun: [0.8, 1.5], color_temperature: [5000, 6500], lamps: [2, 3]}
norms:
  offsets: {Vaccum Cleaning: -0.6, Mopping the Floor: 0.1, Cleaning: 0.3, Carry Drinks: 0.3, Carry Large Objects: -0.4, Starting a conversation: -0.2}
  terms:
    - {action: Vaccum Cleaning, feature: seated people, coef: -0.1}
