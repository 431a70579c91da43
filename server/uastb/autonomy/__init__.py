"""Pure autonomy core (no I/O): kinematics, planning, paths, formation, coverage, targets."""
