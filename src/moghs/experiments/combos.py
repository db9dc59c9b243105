"""Task combinations compared in the MOGHS paper, registered by name.

A combination is an ordered tuple of task names, plus the algorithms its
protocol leaves out (the paper runs no discrete weights on its three-objective
combination: a rule of that experiment, not a limit of the algorithm).
Registering the paper's six lets ``moghs compare --combo flat-design`` say what
the paper ran, while any comma-separated task list (``--combo flat,gap``) works
as an ad-hoc combination named after its tasks.
"""

from __future__ import annotations

import dataclasses

from moghs.errors import MoghsError


@dataclasses.dataclass(frozen=True)
class Combo:
    name: str
    tasks: tuple[str, ...]
    skip: tuple[tuple[str, str], ...] = ()  # (algorithm, why) the protocol leaves out
    description: str = ""

    def skipped(self) -> dict[str, str]:
        return dict(self.skip)


COMBOS: dict[str, Combo] = {}


def register_combo(name: str, tasks: tuple[str, ...], skip: dict[str, str] | None = None,
                   description: str = "") -> Combo:
    combo = Combo(name, tuple(tasks), tuple(sorted((skip or {}).items())), description)
    old = COMBOS.get(name)
    if old is not None and (old.tasks, old.skip) != (combo.tasks, combo.skip):
        raise ValueError(f"combo '{name}' is already registered as {','.join(old.tasks)}")
    COMBOS[name] = combo
    return combo


_PAPER_SKIPS_DWEIGHTS = {"dweights": "the paper runs discrete weights on two objectives only"}

# Table I of the paper: five two-objective combinations and one with three.
register_combo("design-height", ("design", "height"), description="Table I")
register_combo("flat-design", ("flat", "design"), description="Table I")
register_combo("flat-spin", ("flat", "spin"), description="Table I")
register_combo("flat-lowpower", ("flat", "lowpower"), description="Table I")
register_combo("wall-jump", ("wall", "jump"), description="Table I")
register_combo("flat-jump-spin", ("flat", "jump", "spin"), skip=_PAPER_SKIPS_DWEIGHTS,
               description="Table I")


class UnknownComboError(MoghsError, ValueError):
    pass


def resolve_combo(text: str, known_tasks: bool = True) -> Combo:
    """A registered combo, or an ad-hoc one from a comma-separated task list.

    ``known_tasks=False`` (the mock evaluator) accepts any task names in a list;
    registered names resolve to their tasks either way.
    """
    from moghs.config import ConfigError
    from moghs.tasks import parse_task_list
    text = text.strip()
    if text in COMBOS:
        return COMBOS[text]
    if "," in text:
        try:
            tasks = parse_task_list(text, known=known_tasks)
        except ConfigError as exc:
            raise UnknownComboError(f"--combo {text!r}: {exc}") from None
        if len(tasks) < 2:
            raise UnknownComboError("a combination needs at least two tasks")
        return Combo("-".join(tasks), tasks)
    raise UnknownComboError(f"unknown combo '{text}'; registered: {', '.join(COMBOS)} "
                            "(or give tasks separated by commas, e.g. flat,gap)")


# last, so that a plugin importing this module finds every name above
from moghs.plugins import load_plugins as _load_plugins  # noqa: E402

_load_plugins("moghs.combos")
