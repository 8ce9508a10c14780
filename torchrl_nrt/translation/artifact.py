"""The source artifact: a source machine, its potentials, γ and where they came from, as JSON.

Written by the source-training recipe and read by the target recipes (``nrt translate`` too).

Format (``format`` = ``"torchrl_nrt.source/1"``)::

    {"format": ..., "machine": "<the machine in the text format>", "gamma": 0.9,
     "potentials": {"0": 0.81, ...}, "provenance": {"env": "NChain-F", "frames": ..., "seed": ..., ...}}

Examples:
    >>> import tempfile, pathlib
    >>> from torchrl_nrt.envs import load_rm
    >>> from torchrl_nrt.translation.potentials import machine_values
    >>> art = SourceArtifact.from_potentials(machine_values(load_rm("NChain-F"), 0.9),
    ...                                      {"env": "NChain-F", "method": "machine VI"})
    >>> path = art.save(pathlib.Path(tempfile.mkdtemp()) / "source.json")
    >>> SourceArtifact.load(path).potentials[6], SourceArtifact.load(path).rm == load_rm("NChain-F")
    (0.0, True)
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any

from torchrl_nrt.errors import NRTError, RewardMachineError
from torchrl_nrt.rm.machine import RewardMachine
from torchrl_nrt.translation.potentials import Potentials

__all__ = ["FORMAT", "SourceArtifact"]

FORMAT = "torchrl_nrt.source/1"


@dataclass(frozen=True)
class SourceArtifact:
    """A source machine with its potentials.

    Attributes:
        rm: the source machine.
        potentials: source state id → potential (NaN where unvisited).
        gamma: the discount of the source values.
        provenance: free-form facts (env, frames, seed, commit, command).
    """

    rm: RewardMachine
    potentials: dict[int, float]
    gamma: float
    provenance: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_potentials(cls, potentials: Potentials, provenance: dict[str, Any] | None = None) -> SourceArtifact:
        """Wraps :class:`Potentials` with their machine and γ."""
        return cls(potentials.rm, potentials.as_dict(), potentials.gamma, dict(provenance or {}))

    def to_json(self) -> dict[str, Any]:
        """The JSON object (NaN potentials are written as ``null``)."""
        return {
            "format": FORMAT,
            "machine": self.rm.to_text(),
            "propositions": list(self.rm.propositions),
            "exclusive": [sorted(group) for group in self.rm.exclusive],
            "gamma": self.gamma,
            "potentials": {str(s): (None if math.isnan(v) else v) for s, v in self.potentials.items()},
            "provenance": self.provenance,
        }

    def save(self, path: str | PathLike[str]) -> Path:
        """Writes the artifact as JSON; returns the path."""
        out = Path(path)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(self.to_json(), indent=2) + "\n", encoding="utf-8")
        return out

    @classmethod
    def load(cls, path: str | PathLike[str]) -> SourceArtifact:
        """Reads an artifact.

        Raises:
            NRTError: naming the file and the key, for a missing key, a wrong format or bad values.
        """
        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as err:
            raise NRTError(f"{path}: not JSON ({err.msg} at line {err.lineno})") from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            got = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise NRTError(f"{path}: not a source artifact (format {got!r}, expected {FORMAT!r})")
        for key in ("machine", "gamma", "potentials"):
            if key not in data:
                raise NRTError(f"{path}: missing key {key!r}")
        try:
            rm = RewardMachine.from_text(
                data["machine"],
                source=f"{path}:machine",
                propositions=data.get("propositions"),
                exclusive=data.get("exclusive", ()),
            )
        except RewardMachineError as err:
            raise NRTError(f"{path}: bad machine: {err}") from None
        try:
            potentials = {int(s): (math.nan if v is None else float(v)) for s, v in data["potentials"].items()}
            gamma = float(data["gamma"])
        except (TypeError, ValueError, AttributeError):
            raise NRTError(f"{path}: 'potentials' must map state ids to numbers and 'gamma' be a number") from None
        if set(potentials) != set(rm.states):
            raise NRTError(f"{path}: potentials for states {sorted(potentials)!r}, the machine has {list(rm.states)!r}")
        return cls(rm, potentials, gamma, dict(data.get("provenance", {})))
