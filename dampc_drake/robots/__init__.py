"""Robots as data: built-in robot descriptions (``catalog``) and the robot closed loop."""
