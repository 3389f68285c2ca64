"""The stability map's variants: each changes one choice of the paper's final scheme, and
the map (fsr_cosim.stability_map) asks of each the largest sampling period T (s) at which
the closed loop still docks (fsr_cosim.verdict), found by bisection (fsr_cosim.search).
"""
from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from master.errors import MasterError
from master.plan import Override


class StabilityError(MasterError):
    """The map cannot be made as asked (bad bracket, unknown variant, unreadable run)."""


@dataclass(frozen=True)
class Variant:
    """One line of the map: `overrides` are parameter values applied to the base scenario,
    `algorithm` the master's algorithm (None: the scenario's own)."""

    name: str
    description: str
    overrides: tuple[Override, ...] = ()
    algorithm: str | None = None


# each variant changes one choice of the paper's final scheme (docking_case2: tracker
# algorithm 2, tip_acceleration 0, lqr compensation 2 (Eq. 59), design model 1 (M_e*),
# Gauss-Seidel). The original law (algorithm 1) exists for case 1 only.
DEFAULT_VARIANTS = (
    Variant("base", "the scenario as it is (docking_case2: the paper's final scheme)"),
    Variant("original_law", "tracker algorithm 1 (Sec. III law; needs case 1)",
            (Override.at("tracker.algorithm", 1), Override.at("tracker.case", 1))),
    Variant("tip_acceleration", "tracker tip_acceleration term on",
            (Override.at("tracker.tip_acceleration", 1),)),
    Variant("tip_acceleration_filtered", "tip_acceleration term on, measured through a 50 ms low-pass "
            "started from rest (fsr.filters)",
            (Override.at("tracker.tip_acceleration", 1), Override.at("tracker.tip_acceleration_tau", 0.05))),
    Variant("compensation_eq50", "LQR compensation Eq. (50)", (Override.at("lqr.compensation", 1),)),
    Variant("design_model_Me", "LQR design model M_e (Eq. 64 with M_e)", (Override.at("lqr.design_model", 0),)),
    Variant("jacobi", "Jacobi coupling (one sample of delay on every connection)", algorithm="jacobi"),
)


def variants_named(names: Iterable[str], known: Sequence[Variant] = DEFAULT_VARIANTS) -> tuple[Variant, ...]:
    """The variants of `known` with these names, in the given order; StabilityError for an
    unknown or repeated name."""
    by_name = {variant.name: variant for variant in known}
    chosen = list(names)
    unknown = [name for name in chosen if name not in by_name]
    if unknown:
        raise StabilityError(f"unknown variant(s) {', '.join(unknown)}; known: {', '.join(by_name)}")
    if len(set(chosen)) != len(chosen):
        raise StabilityError(f"variant named twice in {', '.join(chosen)}")
    return tuple(by_name[name] for name in chosen)
