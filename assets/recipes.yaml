# Furniture recipes. Local frame: the item's front faces +x; x spans [-0.5, 0.5] x depth,
# y spans [-0.5, 0.5] x length, z spans [0, 1] x height. Parts are given in those
# fractions: box [x0, x1, y0, y1, z0, z1]; cyl [cx, cy, z0, z1, radius] (radius as a
# fraction of the smaller of depth and length); sphere [cx, cy, cz, radius].
# color: main | accent | "#rrggbb". Sizes are sampled in 5 cm steps (2 cm for thin
# items) so that built meshes are reused across scenes.
# solid: false items (rugs) lie on the floor and do not block placement.
# wall: true items hang on a wall (their footprint is their depth off the wall).
# seats / seat_height: how many people can sit on it and at what height (m).
# materials: colour role -> surface material of the textured look (edd_sim/textures.py MATERIALS);
# roles not named are drawn in their plain colour.

sofa:
  size: {length: [1.8, 2.4], depth: [0.85, 1.0], height: [0.8, 0.9]}
  palette: fabric
  accent: wood_dark
  seats: 3
  seat_height: 0.45
  materials: {main: fabric, accent: wood}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.1, 0.5], color: main}
    - {box: [-0.5, -0.22, -0.5, 0.5, 0.5, 1.0], color: main}
    - {box: [-0.5, 0.5, -0.5, -0.41, 0.5, 0.72], color: main}
    - {box: [-0.5, 0.5, 0.41, 0.5, 0.5, 0.72], color: main}
    - {box: [-0.46, 0.46, -0.47, 0.47, 0.0, 0.1], color: accent}

armchair:
  size: {length: [0.8, 0.95], depth: [0.8, 0.9], height: [0.8, 0.95]}
  palette: fabric
  accent: wood_dark
  seats: 1
  seat_height: 0.45
  materials: {main: fabric, accent: wood}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.12, 0.5], color: main}
    - {box: [-0.5, -0.25, -0.5, 0.5, 0.5, 1.0], color: main}
    - {box: [-0.5, 0.5, -0.5, -0.36, 0.5, 0.7], color: main}
    - {box: [-0.5, 0.5, 0.36, 0.5, 0.5, 0.7], color: main}
    - {box: [-0.45, 0.45, -0.45, 0.45, 0.0, 0.12], color: accent}

coffee_table:
  size: {length: [1.0, 1.4], depth: [0.5, 0.7], height: [0.4, 0.48]}
  palette: wood_light
  accent: wood_dark
  materials: {main: wood, accent: wood}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.88, 1.0], color: main}
    - {box: [-0.45, 0.45, -0.45, 0.45, 0.2, 0.28], color: accent}
    - {cyl: [-0.42, -0.44, 0.0, 0.88, 0.06], color: accent}
    - {cyl: [0.42, -0.44, 0.0, 0.88, 0.06], color: accent}
    - {cyl: [-0.42, 0.44, 0.0, 0.88, 0.06], color: accent}
    - {cyl: [0.42, 0.44, 0.0, 0.88, 0.06], color: accent}

tv_stand:
  size: {length: [1.4, 1.9], depth: [0.4, 0.5], height: [1.25, 1.4]}
  palette: wood_dark
  accent: office_grey
  materials: {main: wood, "#202020": metal, "#111111": plastic, "#1c2a3a": screen}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.0, 0.38], color: main}
    - {box: [-0.1, 0.1, -0.08, 0.08, 0.38, 0.45], color: "#202020"}
    - {box: [-0.08, 0.0, -0.45, 0.45, 0.45, 1.0], color: "#111111"}
    - {box: [0.0, 0.02, -0.43, 0.43, 0.47, 0.98], color: "#1c2a3a"}

rug:
  size: {length: [1.6, 2.6], depth: [1.2, 1.8], height: [0.01, 0.01]}
  palette: rug
  accent: board
  solid: false
  materials: {main: carpet, accent: fabric}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.0, 1.0], color: main}
    - {box: [-0.4, 0.4, -0.42, 0.42, 0.0, 1.2], color: accent}

shelf:
  size: {length: [0.8, 1.6], depth: [0.3, 0.4], height: [1.6, 2.0]}
  palette: wood_light
  accent: fabric
  materials: {main: wood, accent: books, "#c0392b": books}
  parts:
    - {box: [-0.5, -0.42, -0.5, 0.5, 0.0, 1.0], color: main}
    - {box: [-0.5, 0.5, -0.5, -0.46, 0.0, 1.0], color: main}
    - {box: [-0.5, 0.5, 0.46, 0.5, 0.0, 1.0], color: main}
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.0, 0.03], color: main}
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.32, 0.35], color: main}
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.64, 0.67], color: main}
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.97, 1.0], color: main}
    - {box: [-0.4, 0.3, -0.4, -0.05, 0.03, 0.25], color: accent}
    - {box: [-0.4, 0.35, 0.1, 0.42, 0.35, 0.55], color: "#c0392b"}
    - {box: [-0.4, 0.3, -0.3, 0.2, 0.67, 0.88], color: accent}

plant:
  size: {length: [0.4, 0.6], depth: [0.4, 0.6], height: [0.8, 1.5]}
  palette: plant_green
  accent: wood_dark
  materials: {main: foliage, accent: plastic}
  parts:
    - {cyl: [0.0, 0.0, 0.0, 0.3, 0.35], color: accent}
    - {sphere: [0.0, 0.0, 0.62, 0.5], color: main}
    - {sphere: [0.12, -0.1, 0.85, 0.35], color: main}

dining_table:
  size: {length: [1.2, 1.8], depth: [0.8, 1.0], height: [0.74, 0.76]}
  palette: wood_light
  accent: wood_dark
  materials: {main: wood, accent: wood}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.93, 1.0], color: main}
    - {cyl: [-0.42, -0.45, 0.0, 0.93, 0.05], color: accent}
    - {cyl: [0.42, -0.45, 0.0, 0.93, 0.05], color: accent}
    - {cyl: [-0.42, 0.45, 0.0, 0.93, 0.05], color: accent}
    - {cyl: [0.42, 0.45, 0.0, 0.93, 0.05], color: accent}

chair:
  size: {length: [0.42, 0.48], depth: [0.45, 0.5], height: [0.85, 0.95]}
  palette: wood_dark
  accent: fabric
  seats: 1
  seat_height: 0.46
  materials: {main: wood, accent: fabric}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.46, 0.52], color: accent}
    - {box: [-0.5, -0.38, -0.5, 0.5, 0.52, 1.0], color: main}
    - {cyl: [-0.4, -0.4, 0.0, 0.46, 0.07], color: main}
    - {cyl: [0.4, -0.4, 0.0, 0.46, 0.07], color: main}
    - {cyl: [-0.4, 0.4, 0.0, 0.46, 0.07], color: main}
    - {cyl: [0.4, 0.4, 0.0, 0.46, 0.07], color: main}

desk:
  size: {length: [1.2, 1.6], depth: [0.7, 0.8], height: [1.2, 1.25]}
  palette: office_white
  accent: office_grey
  materials: {main: plastic, accent: metal, "#222222": plastic, "#1a1a1a": plastic, "#2d4a6b": screen, "#303030": plastic}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.58, 0.62], color: main}
    - {box: [-0.48, 0.48, -0.5, -0.46, 0.0, 0.58], color: accent}
    - {box: [-0.48, 0.48, 0.46, 0.5, 0.0, 0.58], color: accent}
    - {box: [-0.5, -0.46, -0.46, 0.46, 0.3, 0.58], color: accent}
    - {box: [-0.3, -0.2, -0.05, 0.05, 0.62, 0.7], color: "#222222"}
    - {box: [-0.32, -0.26, -0.28, 0.28, 0.7, 1.0], color: "#1a1a1a"}
    - {box: [-0.26, -0.25, -0.26, 0.26, 0.72, 0.98], color: "#2d4a6b"}
    - {box: [-0.05, 0.2, -0.18, 0.18, 0.62, 0.635], color: "#303030"}

office_chair:
  size: {length: [0.55, 0.62], depth: [0.55, 0.62], height: [0.95, 1.1]}
  palette: office_chair
  accent: office_grey
  seats: 1
  seat_height: 0.48
  materials: {main: fabric, accent: metal}
  parts:
    - {box: [-0.42, 0.42, -0.42, 0.42, 0.42, 0.5], color: main}
    - {box: [-0.45, -0.33, -0.38, 0.38, 0.55, 1.0], color: main}
    - {cyl: [0.0, 0.0, 0.08, 0.42, 0.06], color: accent}
    - {box: [-0.45, 0.45, -0.05, 0.05, 0.03, 0.08], color: accent}
    - {box: [-0.05, 0.05, -0.45, 0.45, 0.03, 0.08], color: accent}

cabinet:
  size: {length: [0.8, 1.2], depth: [0.4, 0.5], height: [0.9, 1.3]}
  palette: office_grey
  accent: office_white
  materials: {main: metal, accent: plastic}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.0, 1.0], color: main}
    - {box: [0.5, 0.52, -0.47, -0.02, 0.05, 0.95], color: accent}
    - {box: [0.5, 0.52, 0.02, 0.47, 0.05, 0.95], color: accent}

bench:
  size: {length: [1.4, 2.0], depth: [0.4, 0.45], height: [0.45, 0.46]}
  palette: wood_light
  accent: office_grey
  seats: 3
  seat_height: 0.45
  materials: {main: wood, accent: metal}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.88, 1.0], color: main}
    - {box: [-0.4, 0.4, -0.46, -0.4, 0.0, 0.88], color: accent}
    - {box: [-0.4, 0.4, 0.4, 0.46, 0.0, 0.88], color: accent}

notice_board:
  size: {length: [0.9, 1.5], depth: [0.04, 0.04], height: [1.8, 1.9]}
  palette: board
  accent: wood_dark
  wall: true
  materials: {main: paper, accent: wood, "#f4f4f4": paper, "#f6e27a": paper}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.55, 1.0], color: accent}
    - {box: [-0.5, 0.7, -0.46, 0.46, 0.58, 0.97], color: main}
    - {box: [-0.5, 0.9, -0.4, -0.15, 0.7, 0.9], color: "#f4f4f4"}
    - {box: [-0.5, 0.9, 0.0, 0.3, 0.62, 0.8], color: "#f6e27a"}

whiteboard:
  size: {length: [1.5, 2.2], depth: [0.04, 0.04], height: [2.0, 2.05]}
  palette: office_white
  accent: office_grey
  wall: true
  materials: {accent: metal, "#fbfbfb": plastic}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.45, 1.0], color: accent}
    - {box: [-0.5, 0.7, -0.48, 0.48, 0.47, 0.98], color: "#fbfbfb"}

screen:
  size: {length: [1.6, 2.2], depth: [0.06, 0.06], height: [2.0, 2.1]}
  palette: office_grey
  accent: office_grey
  wall: true
  materials: {"#111111": plastic, "#22466e": screen}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.45, 1.0], color: "#111111"}
    - {box: [0.5, 0.6, -0.47, 0.47, 0.47, 0.98], color: "#22466e"}

conference_table:
  size: {length: [2.6, 4.0], depth: [1.1, 1.4], height: [0.74, 0.76]}
  palette: wood_dark
  accent: office_grey
  materials: {main: wood, accent: metal}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.93, 1.0], color: main}
    - {box: [-0.2, 0.2, -0.4, -0.3, 0.0, 0.93], color: accent}
    - {box: [-0.2, 0.2, 0.3, 0.4, 0.0, 0.93], color: accent}

speaker:
  size: {length: [0.3, 0.4], depth: [0.3, 0.35], height: [0.9, 1.1]}
  palette: office_grey
  accent: office_grey
  materials: {"#1b1b1b": fabric, "#444444": plastic}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.0, 1.0], color: "#1b1b1b"}
    - {cyl: [0.5, 0.0, 0.18, 0.5, 0.38], color: "#444444"}
    - {cyl: [0.5, 0.0, 0.62, 0.82, 0.22], color: "#444444"}

floor_lamp:
  size: {length: [0.35, 0.45], depth: [0.35, 0.45], height: [1.5, 1.7]}
  palette: board
  accent: office_grey
  materials: {main: fabric, accent: metal}
  parts:
    - {cyl: [0.0, 0.0, 0.0, 0.03, 0.5], color: accent}
    - {cyl: [0.0, 0.0, 0.03, 0.8, 0.06], color: accent}
    - {cyl: [0.0, 0.0, 0.8, 1.0, 0.5], color: main}

door:
  size: {length: [0.9, 1.0], depth: [0.05, 0.05], height: [2.05, 2.1]}
  palette: wood_dark
  accent: office_grey
  wall: true
  materials: {main: wood, accent: metal}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.0, 1.0], color: main}
    - {box: [0.5, 1.5, 0.3, 0.4, 0.47, 0.5], color: accent}

window:
  size: {length: [1.0, 1.6], depth: [0.04, 0.04], height: [2.2, 2.3]}
  palette: office_white
  accent: office_white
  wall: true
  materials: {main: plastic, "#a9cfe8": glass}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.38, 1.0], color: main}
    - {box: [-0.5, 0.9, -0.45, 0.45, 0.41, 0.97], color: "#a9cfe8"}

kitchen_counter:
  size: {length: [1.8, 3.0], depth: [0.6, 0.65], height: [0.9, 0.92]}
  palette: office_white
  accent: wood_dark
  materials: {main: plastic, accent: wood, "#d8d8d8": plastic, "#2a2a2a": metal}
  parts:
    - {box: [-0.5, 0.45, -0.5, 0.5, 0.0, 0.94], color: main}
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.94, 1.0], color: accent}
    - {box: [0.45, 0.47, -0.48, -0.02, 0.1, 0.9], color: "#d8d8d8"}
    - {box: [0.45, 0.47, 0.02, 0.48, 0.1, 0.9], color: "#d8d8d8"}
    - {box: [-0.2, 0.2, -0.35, -0.1, 1.0, 1.01], color: "#2a2a2a"}

fridge:
  size: {length: [0.6, 0.75], depth: [0.6, 0.7], height: [1.8, 1.9]}
  palette: office_white
  accent: office_grey
  materials: {main: plastic, accent: metal}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.0, 1.0], color: main}
    - {box: [0.5, 0.53, 0.35, 0.42, 0.45, 0.6], color: accent}
    - {box: [0.5, 0.53, 0.35, 0.42, 0.7, 0.85], color: accent}

bed:
  size: {length: [1.9, 2.1], depth: [0.9, 1.0], height: [0.9, 1.0]}
  palette: office_white
  accent: office_grey
  seats: 1
  seat_height: 0.58
  materials: {main: fabric, accent: plastic, "#ffffff": fabric, "#333333": plastic}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.1, 0.45], color: accent}
    - {box: [-0.48, 0.48, -0.48, 0.48, 0.45, 0.62], color: main}
    - {box: [-0.35, 0.35, -0.46, -0.32, 0.62, 0.7], color: "#ffffff"}
    - {box: [-0.5, 0.5, -0.5, -0.46, 0.1, 1.0], color: accent}
    - {cyl: [-0.42, -0.45, 0.0, 0.1, 0.06], color: "#333333"}
    - {cyl: [0.42, 0.45, 0.0, 0.1, 0.06], color: "#333333"}

round_table:
  size: {length: [0.7, 0.9], depth: [0.7, 0.9], height: [0.74, 0.76]}
  palette: wood_light
  accent: office_grey
  materials: {main: wood, accent: metal}
  parts:
    - {cyl: [0.0, 0.0, 0.95, 1.0, 1.0], color: main}
    - {cyl: [0.0, 0.0, 0.0, 0.95, 0.08], color: accent}
    - {cyl: [0.0, 0.0, 0.0, 0.04, 0.6], color: accent}

school_desk:
  size: {length: [1.1, 1.3], depth: [0.5, 0.6], height: [0.72, 0.76]}
  palette: wood_light
  accent: office_grey
  materials: {main: wood, accent: metal, "#f4f4f4": paper}
  parts:
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.94, 1.0], color: main}
    - {box: [-0.45, 0.45, -0.48, -0.44, 0.0, 0.94], color: accent}
    - {box: [-0.45, 0.45, 0.44, 0.48, 0.0, 0.94], color: accent}
    - {box: [-0.3, 0.1, -0.3, 0.0, 1.0, 1.03], color: "#f4f4f4"}

reception_desk:
  size: {length: [2.0, 3.0], depth: [0.7, 0.8], height: [1.1, 1.15]}
  palette: wood_dark
  accent: office_white
  materials: {main: wood, accent: plastic, "#1a1a1a": plastic}
  parts:
    - {box: [-0.1, 0.5, -0.5, 0.5, 0.0, 1.0], color: main}
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.64, 0.68], color: accent}
    - {box: [-0.4, -0.34, -0.2, 0.2, 0.68, 0.95], color: "#1a1a1a"}

bookcase:
  size: {length: [1.6, 2.4], depth: [0.35, 0.4], height: [2.0, 2.2]}
  palette: wood_dark
  accent: fabric
  materials: {main: wood, accent: books, "#7b2d26": books, "#2d4a7b": books}
  parts:
    - {box: [-0.5, -0.42, -0.5, 0.5, 0.0, 1.0], color: main}
    - {box: [-0.5, 0.5, -0.5, -0.47, 0.0, 1.0], color: main}
    - {box: [-0.5, 0.5, 0.47, 0.5, 0.0, 1.0], color: main}
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.0, 0.03], color: main}
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.24, 0.26], color: main}
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.49, 0.51], color: main}
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.74, 0.76], color: main}
    - {box: [-0.5, 0.5, -0.5, 0.5, 0.97, 1.0], color: main}
    - {box: [-0.42, 0.3, -0.46, 0.46, 0.03, 0.2], color: accent}
    - {box: [-0.42, 0.3, -0.46, 0.46, 0.26, 0.44], color: "#7b2d26"}
    - {box: [-0.42, 0.3, -0.46, 0.46, 0.51, 0.69], color: "#2d4a7b"}
    - {box: [-0.42, 0.3, -0.46, 0.46, 0.76, 0.93], color: accent}
