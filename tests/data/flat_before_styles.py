"""Writes tests/data/flat-before-styles.npz with the code of edd-sim before styles (commit 504cb16):

    git archive 504cb16 | tar -x -C OLD
    PYTHONPATH=OLD python tests/data/flat_before_styles.py tests/data/flat-before-styles.npz

For the first scene of Home, Hallway and SmallOffice at dataset seed 0, with the robot as the only agent
(people, pets and robots have had new models since; the rooms and furniture have not), at 128x72: the
SceneConfig (JSON), the RGB frame and the instance map. Run with today's code it fails: the module paths
of that commit (edd_sim.render, edd_sim.sampling, edd_sim.spec) are gone.
"""

import json
import sys

import numpy as np

from edd_sim.render import Renderer
from edd_sim.sampling import sample_scene, scene_seed
from edd_sim.spec import get_spec

DOMAINS = ("Home", "Hallway", "SmallOffice")

renderer = Renderer(128, 72)
out = {}
for domain in DOMAINS:
    config = sample_scene(get_spec(domain), scene_seed(0, domain, 0))
    config = config.replace(agents=config.agents[:1], groups=())
    frame = renderer.render(config)
    out[f"{domain}_config"] = np.array(json.dumps(config.to_dict()))
    out[f"{domain}_rgb"] = frame.rgb
    out[f"{domain}_instances"] = frame.instances.astype(np.uint8)
np.savez_compressed(sys.argv[1], **out)
