"""THE variant type: one grid variant's name, λ mode, rule and the traced flags it sets.

A sweep runs every axis point with each variant: a fixed λ (``lam=4``) or an adaptive rule
(``adaptive``, the paper's eq. 9; another rule will be ``adaptive_<rule>``). The grid sets
the traced flags of each run from :meth:`Variant.traced_flags`, results.csv stores
``variant, lam_mode, lam, lam_max``, and host code (rows, stats, figures, trackers)
rebuilds the variant from those columns with :meth:`Variant.from_row` and asks it
(:attr:`Variant.is_fixed`) instead of comparing strings. This module imports nothing of
the project, so results.py and the figures can use it without pulling in JAX.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

FIXED, ADAPTIVE = "fixed", "adaptive"
LAM_MODES: tuple[str, ...] = (FIXED, ADAPTIVE)  # the values of results.csv's lam_mode column
PAPER = "paper"  # the adaptive rule of the paper (eq. 9), the one the learners run today
# The mixing fields a sweep sets per variant (not from the config's mixing section).
SET_BY_VARIANT: tuple[str, ...] = ("lam", "adaptive")


@dataclasses.dataclass(frozen=True)
class Variant:
    """One variant of the grid; each runs ``sweep.seeds`` seeds at every axis point.

    ``name`` is the label results.csv and the figures use (``"lam=4"``, ``"adaptive"``);
    ``lam_mode`` is one of :data:`LAM_MODES`; ``rule`` is ``None`` for a fixed λ, else the
    adaptive rule's name (:data:`PAPER`); ``lam`` is the fixed weight (NaN when adaptive)
    and ``lam_max`` the adaptive cap (NaN when fixed). Raises ``ValueError`` on an unknown
    ``lam_mode`` or a rule that does not fit it.
    """

    name: str
    lam_mode: str
    rule: str | None
    lam: float
    lam_max: float

    def __post_init__(self):
        if self.lam_mode not in LAM_MODES:
            raise ValueError(f"variant {self.name!r}: lam_mode must be one of {LAM_MODES}, "
                             f"got {self.lam_mode!r}")
        if (self.rule is None) != (self.lam_mode == FIXED):
            what = ("a fixed variant has no" if self.lam_mode == FIXED
                    else "an adaptive variant needs a")
            raise ValueError(f"variant {self.name!r}: {what} rule, got rule={self.rule!r}")

    @classmethod
    def fixed(cls, lam: float) -> Variant:
        """The fixed-λ variant ``lam=<lam:g>``."""
        return cls(f"lam={lam:g}", FIXED, None, float(lam), math.nan)

    @classmethod
    def adaptive(cls, lam_max: float, rule: str = PAPER) -> Variant:
        """The adaptive variant of ``rule``: named ``adaptive`` (the paper's) or
        ``adaptive_<rule>``."""
        return cls(_adaptive_name(rule), ADAPTIVE, rule, math.nan, float(lam_max))

    @property
    def is_fixed(self) -> bool:
        """A fixed λ (``lam``): no rule, no cap."""
        return self.lam_mode == FIXED

    @property
    def is_adaptive(self) -> bool:
        """λ from the adaptive ``rule``, capped by ``lam_max``."""
        return self.lam_mode == ADAPTIVE

    def traced_flags(self) -> dict[str, Any]:
        """The traced ``mixing.*`` values this variant sets in each of its runs' ``HParams``
        (keys ``mixing.<name>`` for every name of :data:`SET_BY_VARIANT`)."""
        return {"mixing.adaptive": self.is_adaptive,
                "mixing.lam": 0.0 if self.is_adaptive else self.lam}

    @property
    def short_label(self) -> str:
        """The progress bar's name: ``λ4`` for a fixed λ, ``ad`` (``ad_<rule>``) adaptive."""
        if self.is_fixed:
            return f"λ{self.lam:g}"
        return "ad" + self.name.removeprefix(ADAPTIVE) if self.name.startswith(ADAPTIVE) \
            else self.name

    @classmethod
    def from_row(cls, variant: str, lam_mode: str, lam: Any = math.nan,
                 lam_max: Any = math.nan, *, row: int | None = None) -> Variant:
        """The variant of one results.csv / summary.csv row (``lam``, ``lam_max`` may be
        empty cells). The rule is read from the name (``adaptive`` is the paper's,
        ``adaptive_<rule>`` another's): the files have no rule column.

        Raises ``ValueError`` naming the column ``lam_mode`` (and ``row`` when given) if the
        mode is not one of :data:`LAM_MODES`.
        """
        mode = str(lam_mode)
        if mode not in LAM_MODES:
            where = f", row {row}" if row is not None else ""
            raise ValueError(f"column 'lam_mode'{where}: expected one of {LAM_MODES}, "
                             f"got {mode!r}")
        name = str(variant)
        rule = None if mode == FIXED else _rule_of(name)
        return cls(name, mode, rule, _float(lam), _float(lam_max))

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> Variant:
        """:meth:`from_row` of a mapping with ``lam_mode`` and (where known) ``variant``,
        ``lam``, ``lam_max``: a summary record, a :func:`results.variant_order` entry."""
        if isinstance(record, Variant):
            return record
        mode, lam = record["lam_mode"], _float(record.get("lam", math.nan))
        name = record.get("variant")
        if name is None:
            name = f"lam={lam:g}" if mode == FIXED else ADAPTIVE
        return cls.from_row(name, mode, lam, record.get("lam_max", math.nan))


def _adaptive_name(rule: str) -> str:
    return ADAPTIVE if rule == PAPER else f"{ADAPTIVE}_{rule}"


def _rule_of(name: str) -> str:
    prefix = ADAPTIVE + "_"
    return name[len(prefix):] if name.startswith(prefix) and len(name) > len(prefix) else PAPER


def _float(x: Any) -> float:
    if x is None or (isinstance(x, str) and not x.strip()):
        return math.nan
    return float(x)


def split(records: Sequence[Mapping[str, Any]]) -> tuple[list, list]:
    """``(fixed, adaptive)``: the records of fixed-λ and of adaptive variants, in order."""
    fixed = [r for r in records if Variant.from_record(r).is_fixed]
    return fixed, [r for r in records if not Variant.from_record(r).is_fixed]


def fixed_rows(cols: Mapping[str, Any]) -> np.ndarray:
    """Boolean mask of a results table's rows (``cols["lam_mode"]``) with a fixed λ."""
    return np.asarray(cols["lam_mode"]).astype(str) == FIXED


def adaptive_rows(cols: Mapping[str, Any]) -> np.ndarray:
    """Boolean mask of a results table's rows (``cols["lam_mode"]``) with an adaptive λ."""
    return np.asarray(cols["lam_mode"]).astype(str) == ADAPTIVE
