"""What the session does about a decision's outcome beyond answering the selected robots.

With ``coordinator.outcomes`` on, :meth:`Coordinator.decide` labels a turn "wait", "unclear" or "to_group"
(see :class:`m2hri_edge.types.Decision`); this module turns the label into a step the session takes:

- ``wait``: the selected robot answers; the waiting one (``standby``) answers only if it said and did nothing.
- ``unclear``: nobody answers; the robot with the best score looks at the user (head straight ahead, where
  the user stands), inviting them to go on if they meant it. Looking, not asking "are you talking to me?":
  an unclear turn is often one the people meant for each other, and a look does not interrupt them.
- ``to_group``: every selected robot answers, the best-scored first, each seeing the earlier replies.

Each step carries its reason, for the transcript and the console.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from m2hri_edge.types import Action, Decision

LOOK_S = 1.2  # seconds the head takes to turn to the user: a glance, not a stare
# head straight ahead: the robots stand facing the user
LOOK_AT_USER = Action("head", {"yaw_rad": 0.0, "pitch_rad": 0.0, "duration_s": LOOK_S})


@dataclass(frozen=True)
class OutcomeStep:
    """One step the session takes for an outcome, after the selected robots' answers.

    ``kind``: "answer_instead" (the waiting robot answers), "stood_by" (it waited, the other one answered),
    "look" (``action`` by ``agent``), "in_turn" (several answer, in ``order``).
    """

    outcome: str
    kind: str
    agent: str
    reason: str
    action: Action | None = None
    order: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        return {
            "outcome": self.outcome,
            "step": self.kind,
            "agent": self.agent,
            "reason": self.reason,
            "action": self.action.to_dict() if self.action else None,
            "order": list(self.order),
        }


def before_answers(decision: Decision, enabled: bool) -> OutcomeStep | None:
    """The step taken before anybody answers: for ``unclear``, the look; for ``to_group``, the order."""
    if not enabled:
        return None
    if decision.outcome == "unclear" and decision.standby:
        agent = decision.standby[0]
        return OutcomeStep(
            "unclear", "look", agent, f"{agent} looks at the user: {decision.outcome_reason}", LOOK_AT_USER
        )
    if decision.outcome == "to_group" and decision.selected:
        first, *rest = decision.selected
        return OutcomeStep(
            "to_group",
            "in_turn",
            first,
            f"{first} answers first, then {', '.join(rest) or 'nobody'}: {decision.outcome_reason}",
            order=decision.selected,
        )
    return None


def after_answers(decision: Decision, enabled: bool, acted: Mapping[str, bool]) -> OutcomeStep | None:
    """For ``wait``, once the selected robot's turn is over: does the waiting robot answer instead?

    ``acted`` maps each robot that was asked to answer to whether it said or did anything.
    """
    if not enabled or decision.outcome != "wait" or not decision.standby or not decision.selected:
        return None
    first, waiting = decision.selected[0], decision.standby[0]
    if acted.get(first, False):
        return OutcomeStep("wait", "stood_by", waiting, f"{waiting} waited and stays quiet: {first} answered")
    return OutcomeStep(
        "wait",
        "answer_instead",
        waiting,
        f"{waiting} answers: {first} said nothing ({decision.outcome_reason})",
    )
