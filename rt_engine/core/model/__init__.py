"""Physical models: building, MR damper, actuator, compensator, ground motions."""
