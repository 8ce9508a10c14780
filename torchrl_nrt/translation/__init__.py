"""Reward translation: source potentials, machine matching and translated reward tables.

The names load on first use (PEP 562): ``match``, ``translate`` and ``SourceArtifact`` import
neither TorchRL nor tensordict (only :mod:`~torchrl_nrt.translation.estimates` and
:mod:`~torchrl_nrt.translation.tabular` do), so ``nrt match`` and ``nrt translate`` stay quick.

Examples:
    >>> from torchrl_nrt.translation import match
    >>> match.__module__
    'torchrl_nrt.translation.matching'
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from torchrl_nrt.translation.artifact import SourceArtifact
    from torchrl_nrt.translation.estimates import ProductValues, potentials_from_rollout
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
    from torchrl_nrt.translation.potentials import Potentials, machine_values
    from torchrl_nrt.translation.tabular import TabularQ
    from torchrl_nrt.translation.translator import SHAPINGS, translate

_HOMES = {
    "SourceArtifact": "artifact",
    "MatchError": "matching",
    "RMMatch": "matching",
    "all_rm_homomorphisms": "matching",
    "all_rm_isomorphisms": "matching",
    "approximate_match": "matching",
    "is_rm_homomorphic": "matching",
    "is_rm_isomorphic": "matching",
    "match": "matching",
    "rm_homomorphism": "matching",
    "rm_isomorphism": "matching",
    "Potentials": "potentials",
    "ProductValues": "estimates",
    "machine_values": "potentials",
    "potentials_from_rollout": "estimates",
    "TabularQ": "tabular",
    "SHAPINGS": "translator",
    "translate": "translator",
}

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


def __getattr__(name: str) -> Any:
    """Imports the module that defines ``name`` and returns it from there."""
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{home}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
