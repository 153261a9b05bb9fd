"""Device interfaces and drivers: motion capture, robot drive, master device, camera.

Simulated implementations live in ``devices.sim``; real drivers beside them. This package may
import ``controller`` (for the robot model) and never ``study``.
"""
