"""The rehearsal buffer of EDD (paper, "Domain-incremental learning with rehearsal").

The buffer holds sample indices (into the dataset table), at most ``size`` of them,
split equally over the domains seen so far (keyed by domain id; the remainder goes
to the earliest domains). After training domain t, :meth:`ReplayBuffer.add_domain`
adds its training set and brings every domain to its quota. While training domain t,
:meth:`ReplayBuffer.draw` gives n replay samples for n current samples, split evenly
over the past domains.

How a domain comes to its quota is the buffer's ``refill`` (:data:`REFILLS`):

- ``kept`` (the default; the paper's text: "only a subset of examples from each domain is
  retained"): each domain is downsampled from what the buffer kept of it, so its samples
  after domain t are a subset of those after domain t-1 and an image once dropped is gone;
- ``full``: each domain's quota is drawn afresh from that domain's *full* training set
  after every domain, so later quotas hold images the buffer never held before. The buffer
  then remembers every past domain's whole training set (as indices; the images stay in
  the dataset), which a fixed-capacity rehearsal memory does not allow: over a sequence
  the model sees many more distinct past images than ``size``. (The behaviour of the
  paper's released training code.)

:func:`domain_mix` is the once-per-domain replay mix of ``mix=domain`` (:mod:`learners.methods.er`).
"""

from __future__ import annotations

import numpy as np
from edd_sim.errors import EddSimError

SIZE = 60
REFILLS = ("kept", "full")


def quotas(domains: list[str], size: int = SIZE) -> dict[str, int]:
    """Equal per-domain quotas summing to ``size``; the remainder to the earliest domains."""
    if not domains:
        return {}
    base, extra = divmod(size, len(domains))
    return {d: base + (i < extra) for i, d in enumerate(domains)}


def even_split(n: int, k: int) -> list[int]:
    """``n`` split into ``k`` counts differing by at most one (the larger ones first)."""
    base, extra = divmod(n, k)
    return [base + (i < extra) for i in range(k)]


class ReplayBuffer:
    def __init__(self, size: int = SIZE, refill: str = "kept"):
        if refill not in REFILLS:
            raise EddSimError(f"replay buffer: refill {refill!r}; expected {' or '.join(REFILLS)}")
        self.size, self.refill = size, refill
        self.stored: dict[str, np.ndarray] = {}  # domain -> sample indices, insertion order = arrival order
        self.pools: dict[str, np.ndarray] = {}  # refill "full": domain -> its whole training set

    @property
    def domains(self) -> list[str]:
        return list(self.stored)

    def __len__(self) -> int:
        return sum(len(v) for v in self.stored.values())

    def add_domain(self, domain: str, indices, rng: np.random.Generator) -> None:
        """Add a domain's training samples, then bring every domain to its quota (see ``refill``)."""
        if domain in self.stored:
            raise ValueError(f"replay buffer: domain {domain!r} was already added")
        indices = np.asarray(indices, np.int64)
        self.stored[domain] = indices
        if self.refill == "full":
            self.pools[domain] = indices
        for d, quota in quotas(self.domains, self.size).items():
            source = self.pools[d] if self.refill == "full" else self.stored[d]
            self.stored[d] = np.sort(rng.choice(source, quota, replace=False)) if len(source) > quota else source

    def draw(self, n: int, rng: np.random.Generator, replace: bool = False) -> np.ndarray:
        """``n`` replay sample indices split evenly over the stored domains.

        Within a domain samples are drawn without replacement, cycling through fresh
        permutations when more are needed than the domain stores; ``replace``: drawn
        with replacement (uniformly, independently).
        """
        domains = [d for d in self.domains if len(self.stored[d])]
        if not domains or n <= 0:
            return np.zeros(0, np.int64)
        out = []
        for d, k in zip(domains, even_split(n, len(domains))):
            pool = self.stored[d]
            if replace:
                out.append(rng.choice(pool, k, replace=True).astype(np.int64))
                continue
            reps = -(-k // len(pool)) if k else 0
            out.append(np.concatenate([rng.permutation(pool) for _ in range(reps)])[:k] if reps else pool[:0])
        return np.concatenate(out)

    def state_dict(self) -> dict:
        state = {"size": self.size, "domains": self.domains, "stored": [v.tolist() for v in self.stored.values()]}
        if self.refill != "kept":  # a buffer of the default keeps the state it always had
            state.update(refill=self.refill, pools=[self.pools[d].tolist() for d in self.domains])
        return state

    @classmethod
    def from_state(cls, state: dict) -> "ReplayBuffer":
        buf = cls(state["size"], state.get("refill", "kept"))
        buf.stored = {d: np.asarray(v, np.int64) for d, v in zip(state["domains"], state["stored"])}
        if buf.refill == "full":
            buf.pools = {d: np.asarray(v, np.int64) for d, v in zip(state["domains"], state["pools"])}
        return buf


def domain_mix(train_idx, replay: ReplayBuffer, rng: np.random.Generator) -> np.ndarray:
    """The replay mix drawn once for a domain (``mix=domain``), unshuffled: current, then replay.

    With m = max(n, len(replay)) for n current samples: m replay samples split evenly over
    the past domains, drawn with replacement, and the n current samples, or, when the buffer
    holds more than n, m current samples drawn with replacement from the n. Without a
    replay sample it is the current samples alone.
    """
    current = np.asarray(train_idx, np.int64)
    if not len(replay) or not len(current):
        return current
    m = max(len(current), len(replay))
    if m > len(current):
        current = rng.choice(current, m, replace=True).astype(np.int64)
    return np.concatenate([current, replay.draw(m, rng, replace=True)])


class ReservoirBuffer:
    """Reservoir sampling (Vitter's algorithm R) of sample indices with a stored output each.

    The buffer of DER++ and the rehearsal methods built on it: every sample of the stream
    (each batch of each epoch, as the paper's buffer sees it) is kept with probability
    ``size / seen``, replacing a uniformly chosen slot; ``outputs`` holds the network's
    output for the sample when it entered (the "dark knowledge" DER++ replays).
    """

    def __init__(self, size: int = SIZE, width: int = 9):
        self.size, self.width = size, width
        self.indices = np.zeros(0, np.int64)
        self.outputs = np.zeros((0, width), np.float32)
        self.seen = 0

    def __len__(self) -> int:
        return len(self.indices)

    def add(self, indices, outputs, rng: np.random.Generator) -> None:
        indices, outputs = np.asarray(indices, np.int64), np.asarray(outputs, np.float32)
        for i, out in zip(indices, outputs):
            if len(self.indices) < self.size:
                self.indices = np.append(self.indices, i)
                self.outputs = np.concatenate([self.outputs, out[None]])
            else:
                slot = int(rng.integers(0, self.seen + 1))
                if slot < self.size:
                    self.indices[slot], self.outputs[slot] = i, out
            self.seen += 1

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """Positions of ``min(n, len)`` stored samples, without replacement."""
        return rng.choice(len(self.indices), min(n, len(self.indices)), replace=False) if len(self) else \
            np.zeros(0, np.int64)

    def state_dict(self) -> dict:
        return {"size": self.size, "width": self.width, "indices": self.indices.tolist(),
                "outputs": self.outputs.tolist(), "seen": self.seen}

    @classmethod
    def from_state(cls, state: dict) -> "ReservoirBuffer":
        buf = cls(state["size"], state["width"])
        buf.indices = np.asarray(state["indices"], np.int64)
        buf.outputs = np.asarray(state["outputs"], np.float32).reshape(-1, state["width"])
        buf.seen = int(state["seen"])
        return buf
