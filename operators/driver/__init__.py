"""Base driver: velocity and acceleration limits, a command watchdog and an e-stop, between a
planner's commands and a base (simulated or real) that takes ``cmd_vel``."""
