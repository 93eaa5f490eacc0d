"""Controllers: each maps an Observation and its target to joint torques (Nm)."""
