from __future__ import annotations

import warnings

from hypothesis import given, settings

from torchrl_nrt import RewardMachine

from .strategies import machines


@settings(max_examples=200, deadline=None)
@given(machines())
def test_random_machines_round_trip_through_text(rm):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        back = RewardMachine.from_text(rm.to_text(), propositions=rm.propositions)
    assert back == rm
    assert back.to_text() == rm.to_text()
    assert back.states == rm.states and back.terminal_states == rm.terminal_states
