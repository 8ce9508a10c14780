"""Reward translation: source potentials, machine matching and translated reward tables."""

from __future__ import annotations

from torchrl_nrt.translation.artifact import SourceArtifact
from torchrl_nrt.translation.matching import (
    MatchError,
    RMMatch,
    all_rm_homomorphisms,
    all_rm_isomorphisms,
    approximate_match,
    is_rm_homomorphic,
    is_rm_isomorphic,
    match,
    rm_homomorphism,
    rm_isomorphism,
)
from torchrl_nrt.translation.potentials import Potentials, ProductValues, machine_values, potentials_from_rollout
from torchrl_nrt.translation.tabular import TabularQ
from torchrl_nrt.translation.translator import SHAPINGS, translate

__all__ = [
    "SHAPINGS",
    "MatchError",
    "Potentials",
    "ProductValues",
    "RMMatch",
    "SourceArtifact",
    "TabularQ",
    "all_rm_homomorphisms",
    "all_rm_isomorphisms",
    "approximate_match",
    "is_rm_homomorphic",
    "is_rm_isomorphic",
    "machine_values",
    "match",
    "potentials_from_rollout",
    "rm_homomorphism",
    "rm_isomorphism",
    "translate",
]
