"""Task combinations compared in the MOGHS paper, registered by name.

A combination is just an ordered tuple of task names; registering the paper's
six lets ``moghs compare --combo flat-design`` say what the paper ran, while
any comma-separated task list (``--combo flat,gap``) works as an ad-hoc
combination named after its tasks.
"""

from __future__ import annotations

from moghs.errors import MoghsError
COMBOS: dict[str, tuple[str, ...]] = {}


def register_combo(name: str, tasks: tuple[str, ...]) -> None:
    if name in COMBOS and COMBOS[name] != tuple(tasks):
        raise ValueError(f"combo '{name}' is already registered as {','.join(COMBOS[name])}")
    COMBOS[name] = tuple(tasks)


# Table I of the paper: five two-objective combinations and one with three
# (discrete weights is defined for two objectives only, so it sits that one out).
register_combo("design-height", ("design", "height"))
register_combo("flat-design", ("flat", "design"))
register_combo("flat-spin", ("flat", "spin"))
register_combo("flat-lowpower", ("flat", "lowpower"))
register_combo("wall-jump", ("wall", "jump"))
register_combo("flat-jump-spin", ("flat", "jump", "spin"))


class UnknownComboError(MoghsError, ValueError):
    pass


def resolve_combo(text: str) -> tuple[str, tuple[str, ...]]:
    """``(name, tasks)`` of a registered combo or of a comma-separated task list."""
    text = text.strip()
    if text in COMBOS:
        return text, COMBOS[text]
    if "," in text:
        tasks = tuple(t.strip() for t in text.split(",") if t.strip())
        from moghs.tasks import TASKS, UnknownTaskError
        for t in tasks:
            if t not in TASKS:
                raise UnknownTaskError(t)
        if len(set(tasks)) != len(tasks):
            raise UnknownComboError(f"a task is named twice in '{text}'")
        if len(tasks) < 2:
            raise UnknownComboError("a combination needs at least two tasks")
        return "-".join(tasks), tasks
    raise UnknownComboError(f"unknown combo '{text}'; registered: {', '.join(COMBOS)} "
                            "(or give tasks separated by commas, e.g. flat,gap)")
