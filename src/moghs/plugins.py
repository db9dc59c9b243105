"""Third-party tasks, algorithms and combos, found through package entry points.

A package declares, in its ``pyproject.toml``::

    [project.entry-points."moghs.tasks"]
    crawl = "my_package.tasks"        # a module whose import registers tasks

and the groups ``moghs.algorithms`` and ``moghs.combos`` likewise. Each
registry loads its own group when its package is imported (tasks in
``moghs.tasks``, algorithms in ``moghs.search``, combos in
``moghs.experiments.combos``), so plugins are there for the CLI, the Python API
and the worker processes that evaluate designs alike. Importing the entry
point's module is what registers (with the ordinary ``register_task``,
``register_algorithm`` and ``register_combo`` decorators); if it names a
callable, that is called with no arguments.

A plugin that fails to load is reported as one :class:`PluginWarning` naming it
and is skipped: the built-ins and the other plugins still work.
"""

from __future__ import annotations

import warnings
from importlib import metadata

GROUPS = ("moghs.tasks", "moghs.algorithms", "moghs.combos")

_loaded: dict[str, list[str]] = {}


class PluginWarning(UserWarning):
    """A plugin that could not be loaded (and was skipped)."""


def load_plugins(group: str) -> list[str]:
    """Load every entry point of ``group`` once per process; the names that loaded."""
    if group in _loaded:
        return _loaded[group]
    _loaded[group] = names = []
    try:
        points = metadata.entry_points(group=group)
    except Exception as exc:  # noqa: BLE001 - a broken installation must not stop moghs
        warnings.warn(f"could not list the {group} plugins ({type(exc).__name__}: {exc})",
                      PluginWarning, stacklevel=2)
        return names
    for ep in sorted(points, key=lambda e: e.name):
        try:
            obj = ep.load()
            if callable(obj) and not isinstance(obj, type):
                obj()
        except Exception as exc:  # noqa: BLE001 - any failure of a plugin is the plugin's
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else ""
            warnings.warn(f"plugin '{ep.name}' ({group}, {ep.value}) failed to load and is "
                          f"skipped: {type(exc).__name__}{': ' + first if first else ''}",
                          PluginWarning, stacklevel=2)
            continue
        names.append(ep.name)
    return names


def loaded() -> dict[str, list[str]]:
    """The plugins loaded so far, per group (for listings)."""
    return {g: list(n) for g, n in _loaded.items()}
