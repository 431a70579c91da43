"""Pure autonomy core: kinematics, trajectory planning, paths, formation, coverage, targets (no I/O)."""
