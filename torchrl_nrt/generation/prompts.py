"""The prompts of reward-machine generation, after the paper's appendix A.2.3 and A.3.

The conversation (Fig. 8 of the paper) is:

1. a **system** message: the reward-machine definition (A.2.3), the machine's text format, the
   declarative labeler format (the "event function", as JSON instead of the paper's Python) and
   the answer rules;
2. the **few-shot example**: the paper's HalfCheetah task asked and answered (A.3), as user and
   assistant turns;
3. the **task**: the environment description (a text the user writes, like a task manual) with the
   entries the labeler may read, then the three questions asked in turn, (i) the propositions,
   (ii) the event function, (iii) the machine, each answer appended before the next question.

Every answer has a ``Think:`` part and an ``Answer:`` part; the answer proper sits in one fenced
block (JSON for the first two questions, the machine text for the third).

Examples:
    >>> task = Task("HalfCheetah", "The robot must pass x = 2, 4, 6, 8 and reach x = 10.", [Entry("x_position")])
    >>> messages = initial_messages(task)
    >>> [m["role"] for m in messages]
    ['system', 'user', 'assistant', 'user', 'assistant', 'user', 'assistant', 'user']
    >>> print(messages[-1]["content"].splitlines()[0])
    Now the task. Environment description (HalfCheetah):
    >>> question("machine", task)
    'Question: Design the reward machine for the HalfCheetah environment.'
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from torchrl_nrt.generation.entries import Entry, describe_entries
from torchrl_nrt.generation.errors import GenerationError

__all__ = [
    "ANSWER_RULES",
    "FEW_SHOT",
    "LABELER_FORMAT",
    "MACHINE_FORMAT",
    "RM_DEFINITION",
    "STEPS",
    "Example",
    "Task",
    "feedback",
    "format_prompts",
    "initial_messages",
    "question",
    "system_message",
    "task_message",
]

Message = dict[str, str]

#: the three questions, in the order they are asked
STEPS = ("propositions", "labeler", "machine")

RM_DEFINITION = """\
You are familiar with automata theory. A reward machine is defined as follows.

Given a set of propositional symbols P, a set of (environment) states S and a set of actions A, a \
reward machine (RM) is a tuple R_PSA = <U, u0, F, delta_u, delta_r>, where U is a finite set of \
states, u0 in U is the initial state, F is a finite set of terminal states (U and F are disjoint: \
terminal states are not in U), delta_u is the state-transition function U x 2^P -> U u F, and \
delta_r is the reward-transition function U -> [U x U -> R].

A reward machine starts in state u0 and at each later time is in some state u_t in U u F. At \
every step t the machine receives as input a truth assignment sigma_t, the set of exactly those \
propositions in P that are currently true in the environment. For example, in an "open the door \
and get the key" game, sigma_t = {e} if the agent opens the door e, and sigma_t = {k} if the agent \
gets the key k. The machine then moves to the next state u_{t+1} = delta_u(u_t, sigma_t) and outputs \
the reward r_t = delta_r(u_t). This repeats until the machine reaches a terminal state. Reward \
machines can model never-ending tasks by defining F as empty."""

MACHINE_FORMAT = """\
A reward machine is written as text, one item per line ("#" starts a comment):
  line 1: the initial state, a non-negative integer, e.g. "0 # initial state"
  line 2: the terminal states as a list, e.g. "[5] # terminal state" ("[]" for a never-ending task)
  then one line per edge: (u1, u2, 'formula', RewardFunction)
The formula is a propositional formula over the propositions: a name, "!" (not), "&" (and, also \
written by juxtaposition: '!a!c' is !a & !c), "|" (or), parentheses, True, False. The reward \
function is one of ConstantRewardFunction(c) (the constant c), RewardControl() (the environment's \
control penalty), RewardForward() (forward progress plus the control penalty), RewardBackwards() \
(backward progress plus the control penalty). The machine must be deterministic: no two edges \
leaving one state may hold at the same time. No edge leaves a terminal state, and every state is \
reachable from the initial state."""

LABELER_FORMAT = """\
The event function (the labeler) is not code: it is a JSON object that maps each proposition to a \
condition on the environment entries listed with the task. A condition is one of
  {"key": "x_position", "op": ">", "value": 2.0}               compare a scalar entry with a number
  {"key": "observation", "index": 0, "op": "<=", "value": -0.5}  compare one item of a vector entry
  {"all": [condition, ...]}    true when every condition holds (and)
  {"any": [condition, ...]}    true when at least one condition holds (or)
  {"not": condition}           true when the condition does not hold
with "op" one of "<", "<=", ">", ">=", "==", "!=" and "value" a finite number. A nested entry's \
"key" is a list of names, e.g. ["info", "x_position"]. A proposition is true at a step exactly when \
its condition holds on the environment's state after that step."""

ANSWER_RULES = """\
Answer each question in two parts: "Think:" with your reasoning, then "Answer:" followed by exactly \
one fenced block holding the answer:
  the propositions: a ```json block with an object mapping each proposition name to what it means \
(names are letters, digits and "_", starting with a letter; list no negations such as "!c": \
negation belongs in the machine's formulas);
  the event function: a ```json block with the labeler object described above, one condition per \
proposition;
  the reward machine: a ```rm block with the machine text.
Never write program code (Python or any other language) in an answer: answers are read as data, \
never run, and an answer holding code is rejected. When an answer cannot be used you are told why; \
answer the same question again, corrected."""


@dataclass(frozen=True)
class Task:
    """What the prompts are about.

    Attributes:
        name: the environment's name, used in the questions.
        description: the environment description (the user's task manual).
        entries: the entries the labeler may read (:class:`~torchrl_nrt.generation.entries.Entry`, or plain
            keys, whose shape is then unknown).
    """

    name: str
    description: str
    entries: Sequence[Entry] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        object.__setattr__(self, "entries", tuple(Entry.of(e) for e in self.entries))
        if not self.description.strip():
            raise GenerationError(f"the environment description of {self.name!r} is empty")
        if not self.entries:
            raise GenerationError(f"task {self.name!r} lists no entries for the labeler to read")


@dataclass(frozen=True)
class Example:
    """A worked example: a task and its answer (``Think:`` and ``Answer:`` text) to each question."""

    task: Task
    answers: dict[str, str]


_QUESTIONS = {
    "propositions": "Question: Design the set of propositional symbols P for the {name} environment.",
    "labeler": (
        "Question: Design the get event function for the {name} environment with its reward machine, "
        "as the JSON labeler spec."
    ),
    "machine": "Question: Design the reward machine for the {name} environment.",
}


def question(step: str, task: Task) -> str:
    """The question of ``step`` (one of :data:`STEPS`) about ``task``."""
    if step not in _QUESTIONS:
        raise GenerationError(f"unknown step {step!r}; steps: {list(STEPS)!r}")
    return _QUESTIONS[step].format(name=task.name)


def system_message() -> Message:
    """The system message: the RM definition, both formats and the answer rules."""
    parts = ["Reward Machine Description:", RM_DEFINITION, MACHINE_FORMAT, LABELER_FORMAT, ANSWER_RULES]
    return {"role": "system", "content": "\n\n".join(parts)}


def task_message(task: Task, *, lead: str) -> Message:
    """The user message opening a task: its description, its entries and the first question."""
    content = (
        f"{lead} Environment description ({task.name}):\n{task.description.strip()}\n\n"
        f"Entries the event function may read:\n{describe_entries(task.entries)}\n\n"
        f"{question(STEPS[0], task)}"
    )
    return {"role": "user", "content": content}


def feedback(step: str, task: Task, problem: str) -> Message:
    """The user message sent after an unusable answer: the problem and the question again."""
    content = (
        f"Your answer cannot be used: {problem}\n"
        f"Answer again, corrected, in the same form (Think:, then Answer: with one fenced block).\n"
        f"{question(step, task)}"
    )
    return {"role": "user", "content": content}


_EXAMPLE_DESCRIPTION = """\
HalfCheetah is part of the Mujoco environments. This environment is based on the work by \
P. Wawrzynski in "A Cat-Like Robot Real-Time Learning to Run". The HalfCheetah is a 2-dimensional \
robot consisting of 9 body parts and 8 joints connecting them (including two paws). The goal is to \
apply a torque on the joints to make the cheetah run forward (right) as fast as possible, with a \
positive reward allocated based on the distance moved forward and a negative reward allocated for \
moving backward. The torso and head of the cheetah are fixed, and the torque can only be applied to \
the other 6 joints over the front and back thighs (connecting to the torso), shins (connecting to \
the thighs), and feet (connecting to the shins). The robot needs to go through 5 checkpoints \
c (x_position=2), e (x_position=4), f (x_position=6), g (x_position=8), and a (x_position=10). The \
agent gets a reward of 1000 when it reaches a and the control penalization (CP) otherwise. The \
agent's current location is the entry x_position."""

_EXAMPLE_ANSWERS = {
    "propositions": """\
Think: To design the set of propositional symbols P, first I need to find the key events in the \
environment. The robot needs to go through 5 checkpoints c (x_position=2), e (x_position=4), \
f (x_position=6), g (x_position=8), and a (x_position=10). I can use them as the propositional \
symbols: if the agent reaches some checkpoint, it reaches a new reward machine state. The \
situations where the agent does not reach the next checkpoint are the negations !c, !e, !f, !g, \
!a, which the machine's formulas write.

Answer:
```json
{"c": "the robot has passed checkpoint c (x_position > 2)",
 "e": "the robot has passed checkpoint e (x_position > 4)",
 "f": "the robot has passed checkpoint f (x_position > 6)",
 "g": "the robot has passed checkpoint g (x_position > 8)",
 "a": "the robot has reached the goal a (x_position > 10)"}
```""",
    "labeler": """\
Think: Here the events depend on the propositional symbols, so the events are reaching the \
checkpoints, and the entry x_position is the agent's current x position. Comparing it with the \
checkpoints' x positions gives the events.

Answer:
```json
{"c": {"key": "x_position", "op": ">", "value": 2},
 "e": {"key": "x_position", "op": ">", "value": 4},
 "f": {"key": "x_position", "op": ">", "value": 6},
 "g": {"key": "x_position", "op": ">", "value": 8},
 "a": {"key": "x_position", "op": ">", "value": 10}}
```""",
    "machine": """\
Think: To design the reward machine, I need to find the reward machine states first. As \
P = {c, e, f, g, a}, the machine has one state before each checkpoint: states 0 to 4. As the \
agent reaching checkpoint a finishes the game, there is one terminal state, 5. Thus the reward \
machine states are {0, 1, 2, 3, 4, 5}. Besides, the agent gets a reward of 1000 when it reaches a \
and the control penalization (CP) otherwise, so delta_r pays RewardControl() on every edge but the \
last, which pays ConstantRewardFunction(1000).

Answer:
```rm
0 # initial state
[5] # terminal state
(0, 0, '!c', RewardControl())
(0, 1, 'c', RewardControl())
(1, 1, '!e', RewardControl())
(1, 2, 'e', RewardControl())
(2, 2, '!f', RewardControl())
(2, 3, 'f', RewardControl())
(3, 3, '!g', RewardControl())
(3, 4, 'g', RewardControl())
(4, 4, '!a', RewardControl())
(4, 5, 'a', ConstantRewardFunction(1000))
```""",
}

#: the paper's A.3 HalfCheetah example, its event function written as the JSON labeler spec
FEW_SHOT = Example(
    Task(
        "HalfCheetah",
        _EXAMPLE_DESCRIPTION,
        (
            Entry("x_position", description="the robot's x coordinate (m)"),
            Entry("reward_ctrl", description="the control penalty of the last step"),
            Entry("observation", (17,), description="joint positions and velocities"),
        ),
    ),
    _EXAMPLE_ANSWERS,
)


def _example_messages(example: Example) -> list[Message]:
    out = [task_message(example.task, lead="Here is a worked example.")]
    for i, step in enumerate(STEPS):
        if i:
            out.append({"role": "user", "content": question(step, example.task)})
        out.append({"role": "assistant", "content": example.answers[step]})
    return out


def initial_messages(task: Task, *, examples: Sequence[Example] = (FEW_SHOT,)) -> list[Message]:
    """The conversation before the first answer: system, worked examples, the task and question (i)."""
    messages = [system_message()]
    for example in examples:
        messages.extend(_example_messages(example))
    messages.append(task_message(task, lead="Now the task."))
    return messages


def format_prompts(task: Task, *, examples: Sequence[Example] = (FEW_SHOT,)) -> str:
    """Every prompt of the conversation as readable text (what ``nrt generate --dry-run`` prints).

    The later questions are shown after the opening messages; in a run each follows the model's
    previous answer.
    """
    blocks = [f"=== {m['role']} ===\n{m['content']}" for m in initial_messages(task, examples=examples)]
    for step in STEPS[1:]:
        blocks.append(f"=== user (after the model's answer) ===\n{question(step, task)}")
    return "\n\n".join(blocks) + "\n"
