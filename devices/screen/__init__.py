"""The participant's screen (seed Figures 2, 6, 8, 9): the first-person view, the visual cue, and a
person's input (mouse, gamepad, keyboard), in a window of its own process (pygame-ce)."""
