"""An example moghs plugin (see pyproject.toml for its entry points)."""
