"""How much training a demo's runs did: epochs and seconds in the epochs, per run, from their history files.

    python scripts/train_work.py OUT [OUT ...]          # e.g. out/demo and another seed's demo folder

Early stopping decides how many epochs each domain trains (up to ``--epochs``, patience ``--patience``), so
two demos on different seeds can train for very different numbers of epochs with the same code. For each
demo folder and run: the epochs summed over folds and domains, the samples seen, and the seconds spent in
them (``epoch_s``); the last line per folder sums the runs. Pure reading; nothing is trained.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pandas as pd


def work(out: Path) -> pd.DataFrame:
    rows = []
    for run in sorted((out / "runs").iterdir()):
        histories = sorted(run.glob("folds/fold*/history.csv"))
        if not histories:
            continue
        h = pd.concat([pd.read_csv(p) for p in histories])
        rows.append({"demo": str(out), "run": run.name, "epochs": len(h), "samples": int(h["samples"].sum()),
                     "epoch seconds": round(float(h["epoch_s"].sum()), 1)})
    frame = pd.DataFrame(rows)
    total = {"demo": str(out), "run": "all", "epochs": int(frame["epochs"].sum()),
             "samples": int(frame["samples"].sum()), "epoch seconds": round(float(frame["epoch seconds"].sum()), 1)}
    return pd.concat([frame, pd.DataFrame([total])], ignore_index=True)


def main(argv: list[str]) -> int:
    if not argv:
        print("usage: " + __doc__.split("\n\n")[1].strip(), file=sys.stderr)
        return 2
    print(pd.concat([work(Path(a)) for a in argv], ignore_index=True).to_string(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
