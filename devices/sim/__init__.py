"""The simulated lab: robots, motion capture, master device, camera and a synthetic participant,
behind the same interfaces as the real drivers (``devices.interfaces``). Everything is seeded."""
