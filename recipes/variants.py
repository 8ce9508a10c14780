"""The recipes' variant names by algorithm family: what each recipe accepts as ``variant`` and the figures draw.

Each tuple is in legend order: the baseline, the reward machine without translation (RM observation
or counterfactual experiences), the translated reward, and both.

Example:
    >>> FAMILIES["SAC"]
    ('sac', 'sac-crm', 'sac-nrt-reward', 'sac-nrt-crm')
    >>> SIGN_VARIANTS[-1]
    'naive-shaping'
"""

from __future__ import annotations

PPO_VARIANTS = ("ppo", "ppo-rm", "ppo-nrt-reward", "ppo-nrt-rm-reward")
SAC_VARIANTS = ("sac", "sac-crm", "sac-nrt-reward", "sac-nrt-crm")
DQN_VARIANTS = ("dqn", "dqn-crm", "dqn-nrt-reward", "dqn-nrt-crm")
#: the 3D sign task's PPO variants and its naive-shaping baseline
SIGN_VARIANTS = (*PPO_VARIANTS, "naive-shaping")
#: the paper's variants by family, as the headline figures group them
FAMILIES: dict[str, tuple[str, ...]] = {"PPO": PPO_VARIANTS, "SAC": SAC_VARIANTS, "DQN": DQN_VARIANTS}
