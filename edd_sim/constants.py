"""Names that cross module boundaries (DESIGN.md, "Data contracts")."""

# The real datasets' CSV column names, in order, typo included.
ACTIONS: tuple[str, ...] = (
    "Vaccum Cleaning",
    "Mopping the Floor",
    "Carry Warm Food",
    "Carry Cold Food",
    "Carry Drinks",
    "Carry Small Objects",
    "Carry Large Objects",
    "Cleaning",
    "Starting a conversation",
)

# The paper's six domains, in the Default order.
PAPER_DOMAINS: tuple[str, ...] = (
    "Home",
    "BigOffice-2",
    "BigOffice-3",
    "Hallway",
    "MeetingRoom",
    "SmallOffice",
)

AGENT_KINDS: tuple[str, ...] = ("adult", "child", "dog", "cat", "robot")
# Detection classes (what a segmenter can tell apart).
DETECTION_CLASSES: tuple[str, ...] = ("human", "robot", "dog", "cat")
KIND_TO_CLASS = {"adult": "human", "child": "human", "dog": "dog", "cat": "cat", "robot": "robot"}

SCORE_MIN, SCORE_MAX = 1, 5
# ImageNet mean x 255, the fill colour of hidden regions.
MU_RGB = (124, 116, 104)
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)

# MannersDB's raw scene-feature columns, in the public CSV order (norms/mannersdb-features.md).
MANNERSDB_FEATURES: tuple[str, ...] = (
    "Using circle",
    "Using arrow",
    "Number of people",
    "Number of people in group",
    "Group radius",
    "Distance to group",
    "Robot within group?",
    "Robot facing group?",
    "Robot work radius",
    "Distance to closest human",
    "Distance to 2nd closest human",
    "Distance to 3rd closest human",
    "Direction to closest human",
    "Direction to 2nd closest human",
    "Direction to 3rd closest human",
    "Direction from closest human to robot",
    "Robot facing closest human?",
    "Robot facing 2nd closest human?",
    "Robot facing 3rd closest human?",
    "Closest human facing robot?",
    "2nd closest human facing robot?",
    "3d closest human facing robot?",
    "Number of children",
    "Distance to closest child",
    "Number of animals",
    "Distance to closest animal",
    "Number of people sitting/laying in sofa?",
    "Music playing?",
    "Number of agents in scene",
)

# Column headers of text tables (edd-sim info, rater statistics): the actions' names, shortened.
SHORT_ACTIONS = {a: a.replace("Carry ", "").replace("Starting a conversation", "Conversation")
                 .replace("Vaccum Cleaning", "Vacuum").replace("Mopping the Floor", "Mopping") for a in ACTIONS}
