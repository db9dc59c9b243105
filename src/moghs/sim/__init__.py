"""The simulation world: terrain, robot model, motors and stepping (spec evaluation.md §§2-4, 10)."""
