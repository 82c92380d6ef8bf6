"""``edd-sim render``: a few scenes of one domain written for quick looks."""

from __future__ import annotations

from pathlib import Path

from tqdm import tqdm

from edd_sim.guard import output_lock
from edd_sim.io import write_json, write_png
from edd_sim.scene.render import Renderer
from edd_sim.scene.sampling import sample_scene, scene_seed
from edd_sim.scene.spec import DomainSpec


def render_scenes(spec: DomainSpec, n: int, *, seed: int, out: Path, width: int = 256, height: int = 144,
                  renderer: Renderer | None = None) -> list[Path]:
    """Render ``n`` scenes of ``spec``; returns the SceneConfig JSON paths."""
    from viz.contact_sheet import contact_sheet

    out = Path(out)
    with output_lock(out, "edd-sim render"):
        renderer = renderer or Renderer(width, height)
        written, frames, labels = [], [], []
        for i in tqdm(range(n), desc=f"render {spec.domain}", unit="scene"):
            config = sample_scene(spec, scene_seed(seed, spec.domain, i))
            frame = renderer.render(config)
            name = f"{spec.domain}_{i}"
            write_png(out / "rgb" / f"{name}.png", frame.rgb)
            write_png(out / "instances" / f"{name}.png", frame.instances.astype("uint16"))
            table = {str(k): {"kind": v.kind, "agent": v.agent, "pixels": v.pixels} for k, v in frame.table.items()}
            written.append(write_json(out / "scenes" / f"{name}.json", {"config": config.to_dict(),
                                                                        "instances": table}))
            frames.append(frame)
            labels.append(name)
        write_png(out / "contact-sheet.png", contact_sheet(frames, labels))
    return written
