"""Flight controller: the sliding-mode control-allocation core and the autopilot around it."""
