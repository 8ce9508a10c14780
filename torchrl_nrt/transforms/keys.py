"""Default tensordict keys written and read by the transforms (each overridable per transform).

Examples:
    >>> RM_LABELS_KEY, RM_STATE_KEY
    ('rm_labels', 'rm_state')
"""

from __future__ import annotations

__all__ = [
    "ENV_TERMINATED_KEY",
    "RM_LABELS_KEY",
    "RM_STATE_KEY",
    "RM_STATE_ONEHOT_KEY",
    "RM_TRANSITION_KEY",
    "SHAPED_REWARD_KEY",
]

#: bool ``[*batch, len(rm.propositions)]``: the labels of s', in ``rm.propositions`` order.
RM_LABELS_KEY = "rm_labels"
#: int64 ``[*batch]``: the RM state index into ``rm.states``.
RM_STATE_KEY = "rm_state"
#: int64 ``[*batch]``: the transition id taken into the current RM state (edge ids, then "stay" ids).
RM_TRANSITION_KEY = "rm_transition"
#: float ``[*batch, num_states]``: the RM state as a one-hot observation.
RM_STATE_ONEHOT_KEY = "rm_state_onehot"
#: the reward plus the RM reward term, when written beside ``reward``.
SHAPED_REWARD_KEY = "shaped_reward"
#: bool ``[*batch, 1]``: the env's own ``terminated`` before the machine's terminal states are
#: added (written on request: counterfactual replay needs to tell the two apart).
ENV_TERMINATED_KEY = "env_terminated"
