"""What the stress test and its report share: the settings compared and the metrics' names."""

from __future__ import annotations

from dataclasses import dataclass

NONE = "none"
MIN_DAMAGE = 1e-3  # RMSE points: a smaller denominator makes ce_nomask / ce_vs_ref undefined (NaN)
MODEL_METRICS = ("rmse", "pcc", "ccc")


@dataclass(frozen=True)
class Setting:
    source: str
    corruption: str = NONE
    severity: int = 0

    @property
    def label(self) -> str:
        return self.source if self.corruption == NONE else f"{self.source}+{self.corruption}:{self.severity}"
