"""Replay-buffer components for reward machines: counterfactual experiences (CRM)."""

from __future__ import annotations

from torchrl_nrt.replay.crm import CounterfactualReplayBuffer, counterfactual_states

__all__ = ["CounterfactualReplayBuffer", "counterfactual_states"]
