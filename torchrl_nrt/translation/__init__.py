"""Reward translation: source potentials, machine matching and translated reward tables."""

from __future__ import annotations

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

__all__ = [
    "MatchError",
    "RMMatch",
    "all_rm_homomorphisms",
    "all_rm_isomorphisms",
    "approximate_match",
    "is_rm_homomorphic",
    "is_rm_isomorphic",
    "match",
    "rm_homomorphism",
    "rm_isomorphism",
]
