# Rendered shifts (edd_sim/probe/shifts.py; issue 6). One entry per shift: a name (lower-case words
# joined by '-'), a kind, and the kind's parameters. A parameter's value is the change at
# severity 5; severity s applies s/5 of it (factors: factor ** (s/5)), severity 0 is the
# unshifted scene. Kinds without a severity (embodiment, domain) take severity 0 or 1.
#
#   kind        edits       parameters (value at severity 5)
#   lighting    SceneConfig brightness (factor), color_temperature (kelvin of a colour filter),
#                           azimuth (degrees the sun turns), elevation (degrees the sun rises)
#   camera      SceneConfig height (metres), pitch (degrees further down), fovy (degrees),
#                           position (metres moved sideways, in a seeded direction)
#   clutter     DomainSpec  furniture (factor on the furniture rules' counts), kinds (only these rules)
#   crowding    DomainSpec  adults, children, dogs, cats (added to the counts), group_prob (added),
#                           group_size (added)
#   placement   DomainSpec  placement (the robot's placement mix it blends toward), distance (factor)
#   appearance  SceneConfig clothes_palette, trousers_palette (people's colours blend toward a
#                           seeded pick), height (metres added to people's heights)
#   embodiment  SceneConfig model (pepper | nao | pr2): the robot's model and height
#   palette     SceneConfig wall_palette, floor_palette, furniture_palette (colours blend toward a
#                           seeded pick), floor_material (set at any severity >= 1)
#   domain      DomainSpec  domain: scenes of another (extra) domain, labelled with its norms
#   style       rendering   style (textured | flat): the same scenes, masks and labels drawn another way
#
# Optional on every shift: description, severities (the levels a probe renders; default 1-5,
# or [1] for kinds without a severity).
shifts:
  dim:
    kind: lighting
    description: The room's lights dimmed to a quarter.
    brightness: 0.25
  bright:
    kind: lighting
    description: Three times the light.
    brightness: 3.0
  warm-light:
    kind: lighting
    description: A warm (2000 K) colour cast over all lights.
    color_temperature: 2000
  cool-light:
    kind: lighting
    description: A cool (10000 K) colour cast over all lights.
    color_temperature: 10000
  sun-direction:
    kind: lighting
    description: The sun from the other side and lower.
    azimuth: 180
    elevation: -30
  camera-low:
    kind: camera
    description: The camera lowered by up to 1.2 m, toward a robot's eye height.
    height: -1.2
  camera-pitch:
    kind: camera
    description: The camera tilted 20 degrees further down.
    pitch: 20
  camera-wide:
    kind: camera
    description: A 30 degrees wider field of view.
    fovy: 30
  camera-move:
    kind: camera
    description: The camera moved 1.5 m sideways, looking the same way.
    position: 1.5
  clutter-more:
    kind: clutter
    description: Two and a half times as many furniture items.
    furniture: 2.5
  clutter-less:
    kind: clutter
    description: Furniture removed (none at severity 5; doors and windows stay).
    furniture: 0.0
  crowd:
    kind: crowding
    description: Up to six more adults and more conversational groups.
    adults: 6
    group_prob: 0.3
  children:
    kind: crowding
    description: Up to three more children.
    children: 3
  pets:
    kind: crowding
    description: One more dog and one more cat.
    dogs: 1
    cats: 1
  groups:
    kind: crowding
    description: Groups almost always form, with two more members.
    group_prob: 0.8
    group_size: 2
  robot-in-group:
    kind: placement
    description: The robot inside or facing a group (or near a person) instead of the domain's mix.
    placement: {in_group: 0.4, facing_group: 0.4, near_human: 0.2}
  robot-far:
    kind: placement
    description: The robot twice as far from the people it stands near.
    distance: 2.0
  clothes:
    kind: appearance
    description: People in other clothes and up to 25 cm shorter.
    clothes_palette: rug
    trousers_palette: fabric
    height: -0.25
  nao:
    kind: embodiment
    description: A NAO-like small humanoid instead of the Pepper-like robot.
    model: nao
  pr2:
    kind: embodiment
    description: A PR2-like mobile manipulator instead of the Pepper-like robot.
    model: pr2
  walls-floor:
    kind: palette
    description: Grey walls and a carpeted office floor.
    wall_palette: office_grey
    floor_palette: floor_carpet_office
    floor_material: carpet
  furniture-colours:
    kind: palette
    description: Furniture in other colours.
    furniture_palette: rug
  kitchen:
    kind: domain
    domain: Kitchen
  cafe:
    kind: domain
    domain: Cafe
  classroom:
    kind: domain
    domain: Classroom
  library:
    kind: domain
    domain: Library
  hospital-ward:
    kind: domain
    domain: HospitalWard
  lobby:
    kind: domain
    domain: Lobby
  flat-look:
    kind: style
    description: The same scenes drawn flat (one colour per part, no textures, no lamps) - how much of a score is the look.
    style: flat
