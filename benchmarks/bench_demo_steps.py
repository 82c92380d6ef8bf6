"""Benchmark: each of the demo's per-step savings against the plainer way it avoids, in alternating rounds.

    .venv/bin/python benchmarks/bench_demo_steps.py [--rounds 5] [--epochs 3] [--scenes 2] [--images 256]
                                                    [--only training|renders|meshes|trunk|plain|folded|build|labels|batch]

1. **Training a demo run-fold's tail** (``learners.train.train_step`` on a DualBranch's :class:`Tail` past
   all 19 frozen blocks, on cached trunk outputs of the demo's shape: 2 views x 1280, batch 32, ER's 1:1
   replay of 300 samples, one torch thread as each of the demo's two parallel runs has) with the fused Adam
   kernel that ``train_step`` uses (:func:`learners.train.adam`) against torch's default Adam on the CPU
   (the for-loop implementation), same samples, same seed.
2. **A probe's renders**: its baseline and two shifted sets are three ``generate`` calls (``--scenes`` per
   domain of two domains each, 2 workers), each starting its own pool of render processes,
   against the same three calls in one :func:`edd_sim.data.scene_jobs.shared_pool`. Each side renders into a
   fresh folder every round.
3. **A textured scene's new part meshes** (``edd_sim.scene.surfaces.part_mesh``): the four arrays read back from
   the mesh cache's ``parts/`` folder against parsing each GLB with trimesh and computing them, on the part meshes of ``--scenes-meshes`` textured scenes of the six paper
   domains; the arrays are checked to be the same.
4. **A fold's frozen-trunk outputs** (:func:`learners.frozen.trunk_outputs`, all 19 blocks of both encoders of
   a DualBranch from the shipped sim weights, ``--images`` views of 128x72, batch 64, one torch thread as
   each of the demo's parallel runs has), with :class:`learners.networks.Normalise` handing the convolutions
   channels-last tensors, against the same with NCHW tensors; the outputs
   are checked to agree to 1e-4.
5. **A textured scene's plain parts** (those drawn in one colour; ``textured_body`` in
   :mod:`edd_sim.scene.render`): SAPIEN render shapes made from the arrays the process built the meshes from
   (:func:`edd_sim.scene.surfaces.plain_mesh`) against SAPIEN importing each GLB file. The meshes
   are those of ``--scenes-meshes`` fresh scenes per paper domain; the file side imports fresh copies each
   round (SAPIEN keeps what it imported by file name, and a render process meets most people once).

6. **Folded BatchNorms** (:func:`learners.networks.batchnorms_folded`): a fold's frozen-trunk outputs as in 4
   (channels-last both sides) with every BatchNorm folded into its convolution, as ``view_trunk`` and
   ``predict`` run them, against the convolutions and BatchNorms run one after the other; the
   outputs are checked to agree to 1e-4.
7. **A render process's scene builds** (``Renderer.build`` of the textured look, ``--scenes-build`` scenes
   per paper domain, one process): with :func:`edd_sim.scene.surfaces.plain_mesh` cached in the process
   against computing each plain part's arrays again at every use (the built arrays themselves stay
   cached either way). Each side builds the same scenes, after a warm-up pass over them.

8. **A scene's expected scores** (:func:`edd_sim.labels.norm_model.expected_scores`, ``--scenes-build`` scenes
   per paper domain): the raw features as one float row (:func:`edd_sim.labels.norm_model.raw_inputs`) against
   a one-row pandas frame encoded column by column (``raw_table`` and ``encode_table``, written out
   here); the scores are checked to be the same, byte for byte.

9. **The inference batch on the CPU** (:func:`learners.networks.inference_batch`): a fold's frozen-trunk
   outputs as in 6 (BatchNorms folded both sides) in batches of 32 images against 64; the outputs are
   checked to agree to 1e-4.

The headlines are medians of per-round speed ratios (``benchmarks/measure.py``); the load average before and
after is printed with each.
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from measure import alternate, record  # noqa: E402


def training(rounds: int, epochs: int) -> None:
    import numpy as np
    import torch

    from learners import train
    from learners.frozen import Tail
    from learners.networks import build_model
    from learners.replay import ReplayBuffer
    from learners.train import TrainSettings, train_step

    torch.set_num_threads(1)
    n, n_val = 900, 300  # a domain's 600 images of a 2-fold demo split into train / val, and room for replay
    gen = torch.Generator().manual_seed(0)
    trunk = torch.randn(n + n_val + 300, 2, 1280, 1, 1, generator=gen)
    targets = torch.rand(len(trunk), 9, generator=gen)
    settings = TrainSettings(lr=0.0003, epochs=epochs, patience=epochs, min_delta=0.0)
    start, _ = build_model("dual", weights="none")
    default_adam = train.adam

    def torch_default(params, lr):  # what train_step built before: torch picks the for-loop on the CPU
        return torch.optim.Adam(params, lr=lr, weight_decay=0.0)

    def side(make):
        def run():
            import copy

            model = copy.deepcopy(start)
            replay = ReplayBuffer(300)
            replay.add_domain("prior", np.arange(n + n_val, len(trunk)), np.random.default_rng(0))
            train.adam = make
            try:
                train_step(Tail(model, 19), trunk, targets=targets, train_idx=np.arange(n),
                           val_idx=np.arange(n, n + n_val), settings=settings,
                           seed=1, device="cpu", replay=replay)
            finally:
                train.adam = default_adam
        return run

    base, fused = "torch's default Adam", "fused Adam"
    t = alternate({base: side(torch_default), fused: side(default_adam)}, rounds=rounds)
    print(f"1. a demo tail's training: {epochs} epochs of {n} + {n} replayed samples, 1 torch thread")
    print(t.report(fused, base))
    record("bench_demo_steps.py (Adam)", "a demo run-fold's training (frozen trunk, 1 thread): fused Adam vs torch's "
               "default (for-loop) Adam", f"{t.headline(fused, base)}; {t.load_text()}")


def renders(rounds: int, scenes: int) -> None:
    from edd_sim.data.generate import generate
    from edd_sim.data.scene_jobs import shared_pool

    counter = itertools.count()
    sets = ["baseline", "dim", "nao"]
    with tempfile.TemporaryDirectory() as tmp:
        def three_calls():
            folder = Path(tmp) / f"r{next(counter)}"
            for name in sets:  # three datasets, as a probe's baseline and two shifted sets
                generate(["Home", "Hallway"], scenes, seed=7, out=folder / name, workers=2, progress=False)

        def shared():
            with shared_pool(2):
                three_calls()

        t = alternate({"a pool per call": three_calls, "one shared pool": shared}, rounds=rounds)
    print(f"2. a probe's renders: {len(sets)} generate calls of {scenes} scenes x 2 domains, 2 workers")
    print(t.report("one shared pool", "a pool per call", unit="scenes/s", work=len(sets) * 2 * scenes))
    record("bench_demo_steps.py (pool)", "a probe's three render calls: one shared pool vs a pool started per call",
               f"{t.headline('one shared pool', 'a pool per call')}; {t.load_text()}")


def part_meshes(rounds: int, scenes: int) -> None:
    import numpy as np

    from edd_sim.constants import PAPER_DOMAINS
    from edd_sim.scene import assets, surfaces
    from edd_sim.scene.render import scene_items
    from edd_sim.scene.sampling import sample_scene, scene_seed
    from edd_sim.scene.spec import get_spec

    paths = sorted({part.mesh for i in range(scenes) for d in PAPER_DOMAINS
                    for item in scene_items(sample_scene(get_spec(d), scene_seed(5, d, i))) if item.box is None
                    for part in item.parts if part.material})
    stored = surfaces.part_mesh.__wrapped__  # the disk cache without this process's lru_cache
    for path in paths:  # both sides' files in the page cache; the disk cache filled
        assert all(np.array_equal(a, b) and a.dtype == b.dtype for a, b in zip(stored(path), surfaces._part_mesh(path)))
    def parsed():  # what part_mesh did before: trimesh parses the GLB (not the arrays kept beside it)
        built = assets.built_mesh
        assets.built_mesh = lambda path: None
        try:
            return [surfaces._part_mesh(p) for p in paths]
        finally:
            assets.built_mesh = built

    t = alternate({"parsed with trimesh": parsed, "from the disk cache": lambda: [stored(p) for p in paths]},
                  rounds=rounds)
    _mesh_report(t, "from the disk cache", "parsed with trimesh", len(paths), scenes * len(PAPER_DOMAINS),
                 f"3. part meshes with a material of {scenes} scenes per paper domain", "meshes",
                 "a textured scene's part meshes: arrays from the disk cache vs the GLB parsed with trimesh",
                 " whose meshes are all new to the process")


def _mesh_report(t, new: str, old: str, meshes: int, scenes: int, title: str, row: str, what: str,
                 note: str = "") -> None:
    """A mesh benchmark's report: the timings, what it saves per scene, and its README row."""
    print(f"{title}: {meshes} meshes")
    print(t.report(new, old, unit="meshes/s", work=meshes))
    per = 1000 * (t.median(old) - t.median(new)) / scenes
    print(f"saved per scene{note}: {per:.1f} ms")
    record(f"bench_demo_steps.py ({row})", what, f"{t.headline(new, old)}; {per:.0f} ms a scene; {t.load_text()}")


def _trunk_inputs(images: int):
    """The shipped sim encoder's DualBranch and ``images`` random two-view images at 128x72, one torch thread."""
    import torch

    from learners.networks import build_model

    torch.set_num_threads(1)
    model, _ = build_model("dual", weights="sim")
    views = torch.randint(0, 256, (images, 2, 3, 72, 128), dtype=torch.uint8, generator=torch.Generator().manual_seed(0))
    return model, views


def _compare_trunks(sides: dict, old: str, new: str, rounds: int, images: int, title: str, row: str, what: str) -> None:
    """Two ways of a fold's frozen-trunk outputs (``sides``: name -> a call), checked to agree to 1e-4, timed in
    alternating rounds and reported."""
    import torch

    a, b = sides[old](), sides[new]()
    assert torch.allclose(a, b, atol=1e-4, rtol=1e-4), float((a - b).abs().max())
    t = alternate(sides, rounds=rounds)
    print(f"{title}: frozen-trunk outputs of {images} two-view images at 128x72 (1 thread); largest difference "
          f"{float((a - b).abs().max()):.1e}")
    print(t.report(new, old, unit="images/s", work=images))
    record(f"bench_demo_steps.py ({row})", f"a fold's frozen-trunk outputs (19 blocks, 2 views, 1 thread): {what}",
               f"{t.headline(new, old)}; {t.load_text()}")


def _patched(owner, name: str, value, call):
    """``call`` run with ``owner.name`` set to ``value`` (put back after)."""
    def run():
        kept = getattr(owner, name)
        setattr(owner, name, value)
        try:
            return call()
        finally:
            setattr(owner, name, kept)
    return run


def trunk(rounds: int, images: int) -> None:
    from learners.frozen import BLOCKS, trunk_outputs
    from learners.networks import Normalise

    model, views = _trunk_inputs(images)

    def nchw(self, x):  # what Normalise returned before
        return (x.float() - self.mean) / self.std

    def outputs():
        return trunk_outputs(model, views, k=BLOCKS, device="cpu")

    _compare_trunks({"NCHW": _patched(Normalise, "forward", nchw, outputs), "channels-last": outputs}, "NCHW",
                    "channels-last", rounds, images, "4", "trunk", "channels-last vs NCHW tensors")


def folded(rounds: int, images: int) -> None:
    from learners import networks
    from learners.frozen import BLOCKS, trunk_outputs

    model, views = _trunk_inputs(images)

    def outputs():
        return trunk_outputs(model, views, k=BLOCKS, device="cpu")

    apart = _patched(networks, "batchnorms_folded", contextlib.nullcontext, outputs)  # before: run as they are
    _compare_trunks({"BatchNorms apart": apart, "BatchNorms folded": outputs}, "BatchNorms apart", "BatchNorms folded",
                    rounds, images, "6", "folded", "BatchNorms folded into the convolutions vs run apart")


def batch(rounds: int, images: int) -> None:
    from learners.frozen import BLOCKS, trunk_outputs
    from learners.networks import inference_batch

    model, views = _trunk_inputs(images)
    new = inference_batch("cpu")

    def side(size):
        return lambda: trunk_outputs(model, views, k=BLOCKS, device="cpu", batch=size)

    _compare_trunks({"batch 64": side(64), f"batch {new}": side(new)}, "batch 64", f"batch {new}", rounds, images,
                    "9", "batch", f"batches of {new} vs 64 images")


def scene_builds(rounds: int, scenes: int) -> None:
    from edd_sim.constants import PAPER_DOMAINS
    from edd_sim.scene import surfaces
    from edd_sim.scene.render import Renderer, scene_items
    from edd_sim.scene.sampling import sample_scene, scene_seed
    from edd_sim.scene.spec import get_spec

    configs = [sample_scene(get_spec(d), scene_seed(7, d, i)) for i in range(scenes) for d in PAPER_DOMAINS]
    renderer = Renderer(256, 144)
    cached = surfaces.plain_mesh

    def side(plain):
        def run():
            surfaces.plain_mesh = plain
            try:
                for config in configs:
                    renderer.build(config)
            finally:
                surfaces.plain_mesh = cached
        return run

    side(cached)()  # every mesh built or read once, as in a render process that has met them
    t = alternate({"computed at each use": side(cached.__wrapped__), "cached in the process": side(cached)},
                  rounds=rounds)
    plain = sum(1 for c in configs for item in scene_items(c) if item.box is None for p in item.parts if not p.material)
    _mesh_report(t, "cached in the process", "computed at each use", plain,
                 len(configs), f"7. scene builds of {scenes} scenes per paper domain", "build",
                 "a render process's textured scene builds: plain parts cached in the process vs computed at each use")


def labels(rounds: int, scenes: int) -> None:
    import numpy as np

    from edd_sim.constants import ACTIONS, PAPER_DOMAINS
    from edd_sim.labels import norm_model as N
    from edd_sim.labels.features import ABSENT_DIRECTION, ABSENT_DISTANCE, scene_features, scene_terms
    from edd_sim.scene.sampling import sample_scene, scene_seed
    from edd_sim.scene.spec import get_spec

    model = N.default_model()
    scenes_ = [(sample_scene(get_spec(d), scene_seed(8, d, i)), get_spec(d)) for i in range(scenes) for d in PAPER_DOMAINS]

    def encode_table(table):  # before: one pandas column per encoded feature
        columns = []
        for name in model.encoded_features:
            base, _, part = name.partition("|")
            x = table[base].to_numpy(dtype=float)
            if part == "present":
                columns.append((x < (ABSENT_DISTANCE if N.is_distance(base) else ABSENT_DIRECTION)).astype(float))
            elif part == "m/7":
                columns.append(np.where(x < ABSENT_DISTANCE, np.clip(x, 0.0, 7.0) / 7.0, 1.0))
            elif part in ("sin", "cos"):
                trig = np.sin if part == "sin" else np.cos
                columns.append(np.where(x < ABSENT_DIRECTION, trig(np.deg2rad(x)), 0.0))
            else:
                lo, hi = model.ranges[base]
                columns.append(np.clip((x - lo) / (hi - lo), 0.0, 1.0))
        return np.stack(columns, axis=1)

    def pandas_scores(config, spec):  # before: expected_scores through a one-row frame
        raw = scene_features(config)
        table = N.raw_table(raw)
        circle, arrow = encode_table(table), encode_table(table.assign(**{"Robot work radius": 0.0}))
        is_arrow = np.array([N.SCENE_TYPE[a] == "arrow" for a in ACTIONS])
        pred = np.clip(np.where(is_arrow, arrow @ model.coefs.T, circle @ model.coefs.T) + model.intercepts,
                       N.SCORE_MIN, N.SCORE_MAX)
        return N.apply_modifiers(pred[0], raw, terms_values=scene_terms(config), norms=spec.norms)

    def side(score):
        return lambda: np.stack([score(c, s) for c, s in scenes_])

    assert side(pandas_scores)().tobytes() == side(model.expected_scores)().tobytes()
    t = alternate({"one-row pandas frame": side(pandas_scores), "one float row": side(model.expected_scores)},
                  rounds=rounds)
    print(f"8. expected scores of {len(scenes_)} scenes (the same bytes either way)")
    print(t.report("one float row", "one-row pandas frame", unit="scenes/s", work=len(scenes_)))
    per = 1000 * (t.median("one-row pandas frame") - t.median("one float row")) / len(scenes_)
    print(f"saved per scene: {per:.1f} ms")
    record("bench_demo_steps.py (labels)", "a scene's expected scores: one float row vs a one-row pandas frame",
               f"{t.headline('one float row', 'one-row pandas frame')}; {per:.0f} ms a scene; {t.load_text()}")


def plain_parts(rounds: int, scenes: int) -> None:
    import shutil

    import sapien

    from edd_sim.constants import PAPER_DOMAINS
    from edd_sim.scene.render import scene_items
    from edd_sim.scene.sampling import sample_scene, scene_seed
    from edd_sim.scene.spec import get_spec
    from edd_sim.scene import assets
    from edd_sim.scene.surfaces import plain_mesh

    assets.BUILT_KEEP = 1 << 20  # keep every built mesh for the rounds (a render uses its own at once)
    parts = [part for i in range(scenes) for d in PAPER_DOMAINS
             for item in scene_items(sample_scene(get_spec(d), scene_seed(6, d, i))) if item.box is None
             for part in item.parts if not part.material and plain_mesh(part.mesh) is not None]
    material = sapien.render.RenderMaterial(base_color=[0.5, 0.5, 0.5, 1.0])
    copies = Path(tempfile.mkdtemp(prefix="bench-plain-"))
    fresh = []  # one set of copies per call, made before timing: new names, so that SAPIEN imports them anew
    for r in range(rounds + 1):  # + the warm-up call
        (copies / str(r)).mkdir()
        fresh.append([shutil.copy(p.mesh, copies / str(r) / f"{n}.glb") for n, p in enumerate(parts)])

    def from_files():
        paths = fresh.pop()
        return [sapien.render.RenderShapeTriangleMesh(str(path), [p.scale] * 3, material) for path, p in zip(paths, parts)]

    def from_arrays():
        shapes = []
        for p in parts:
            shape = sapien.render.RenderShapeTriangleMesh(*plain_mesh(p.mesh), material)
            shape.set_scale([p.scale] * 3)
            shapes.append(shape)
        return shapes

    t = alternate({"SAPIEN imports the GLB": from_files, "from the built arrays": from_arrays}, rounds=rounds)
    shutil.rmtree(copies, ignore_errors=True)
    _mesh_report(t, "from the built arrays", "SAPIEN imports the GLB", len(parts), scenes * len(PAPER_DOMAINS),
                 f"5. plain parts of {scenes} fresh scenes per paper domain", "plain",
                 "a textured scene's plain parts: SAPIEN shapes from the built arrays vs SAPIEN importing each GLB")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--scenes", type=int, default=2, help="scenes per domain in each of the three sets")
    parser.add_argument("--scenes-meshes", type=int, default=4, help="scenes per domain whose part meshes are read")
    parser.add_argument("--images", type=int, default=256, help="two-view images of the trunk benchmark")
    parser.add_argument("--scenes-build", type=int, default=10,
                        help="scenes per domain of the scene-build and labels benchmarks")
    benches = {"training": lambda: training(args.rounds, args.epochs),
               "renders": lambda: renders(args.rounds, args.scenes),
               "meshes": lambda: part_meshes(args.rounds, args.scenes_meshes),
               "trunk": lambda: trunk(args.rounds, args.images),
               "plain": lambda: plain_parts(args.rounds, args.scenes_meshes),
               "folded": lambda: folded(args.rounds, args.images),
               "build": lambda: scene_builds(args.rounds, args.scenes_build),
               "labels": lambda: labels(args.rounds, args.scenes_build),
               "batch": lambda: batch(args.rounds, args.images)}
    parser.add_argument("--only", choices=list(benches), help="run one of them")
    args = parser.parse_args()
    for name, bench in benches.items():
        if args.only in (None, name):
            bench()


if __name__ == "__main__":
    main()
