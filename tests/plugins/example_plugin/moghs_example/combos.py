"""A combo registered by a callable entry point (called once when moghs loads plugins)."""


def register():
    from moghs.experiments.combos import register_combo
    register_combo("limbs-design", ("limbs", "design"), description="example plugin")
