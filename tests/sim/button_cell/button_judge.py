"""The button cell's judge: what the simulator's ground truth says a module did."""

from __future__ import annotations

from button_cell.button_world import CAP_RADIUS, CLICK


def after(st, subtask: str) -> str | None:
    """The fault ``subtask`` just caused, or None."""
    w = st.cell
    if w.collisions:
        return "collision with the table"
    if subtask == "P1" and abs(w.finger[0] - w.button_x) > CAP_RADIUS:
        return "finger not over the button"
    if subtask == "P2" and w.deepest < CLICK:
        return "button not pressed"
    return None
