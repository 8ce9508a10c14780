"""The success levels the results are read at: the one home of "first ≥ 0.8" and "held".

A run *reaches* the target at its first evaluation with deterministic success ≥ :data:`SUCCESS`;
it *holds* it when, from there on, no evaluation falls below :data:`HOLD_FLOOR` and the final one
is ≥ :data:`SUCCESS` (the targets the results of ``docs/results/README.md`` are read against).
How long it stays there is counted by :func:`at_level_from_first`. ``results_table.py``,
``summarize_results.py`` and ``evaluation_table.py`` read through it.
"""

from __future__ import annotations

from collections.abc import Sequence

#: the success rate a run must reach (and end at) to meet the target
SUCCESS = 0.8
#: the lowest success rate allowed after the first evaluation at :data:`SUCCESS` for the run to hold it
HOLD_FLOOR = 0.6


def success_rates(rows: Sequence[dict]) -> list[float]:
    """The deterministic success rates (``eval_success_rate``) of a run's results rows, in their order.

    >>> success_rates([{"frames": 25, "eval_success_rate": 0.1}, {"frames": 50, "eval_success_rate": 0.9}])
    [0.1, 0.9]
    """
    return [r["eval_success_rate"] for r in rows]


def first_at(rates: Sequence[float], level: float = SUCCESS) -> int | None:
    """Index of the first rate ≥ ``level``, ``None`` when none reaches it.

    >>> first_at([0.0, 0.5, 0.9, 1.0])
    2
    >>> first_at([0.0, 0.5, 0.9], level=0.5)
    1
    >>> first_at([0.1, 0.7]) is None
    True
    """
    return next((i for i, rate in enumerate(rates) if rate >= level), None)


def held(rates: Sequence[float]) -> bool:
    """Whether the evaluations (in frame order) reach :data:`SUCCESS` and hold it to the end.

    >>> held([0.2, 0.9, 0.6, 0.8])
    True
    >>> held([0.9, 0.5, 1.0])  # a later evaluation below the floor
    False
    >>> held([0.9, 1.0, 0.7])  # the final one below the target
    False
    >>> held([0.0, 0.7])
    False
    """
    first = first_at(rates)
    return first is not None and min(rates[first:]) >= HOLD_FLOOR and rates[-1] >= SUCCESS


def at_level_from_first(rates: Sequence[float]) -> tuple[int, int] | None:
    """``(k, n)``: of the ``n`` evaluations from the first at :data:`SUCCESS` on (it included), ``k`` are at
    ≥ :data:`SUCCESS`; ``None`` when none reaches it. A run held on its last evaluation only reads ``(1, 1)``.

    >>> at_level_from_first([0.2, 0.9, 0.6, 0.8])
    (2, 3)
    >>> at_level_from_first([0.0, 0.0, 0.9])
    (1, 1)
    >>> at_level_from_first([0.1, 0.7]) is None
    True
    """
    first = first_at(rates)
    if first is None:
        return None
    later = rates[first:]
    return sum(rate >= SUCCESS for rate in later), len(later)
