"""The compiled trial loop: the simulated lab, the synthetic participant and the controller in
machine code (numba), for the many trials of ``study power`` and the synthetic sessions.

It compiles the same scalar sources the Python loop runs (:func:`controller.step.step_core` and
the laws it calls), with one substitution: :func:`controller.numeric.hypot` becomes a port of
CPython's ``math.hypot`` (the C library's ``hypot`` differs from it in the last bit now and then),
so both loops give the same results to the bit. Importing this package imports numba (about a
second); nothing else in the project does.
"""

from controller import decomposition, feedback, grasping, tracking
from study.kernel.jit import compiled, shared

# The control laws the controller step calls, compiled from their own source wherever compiled
# code calls them.
shared(
    feedback.feasible_component,
    feedback.feasible_direction,
    feedback.mismatch,
    feedback.haptic_cue,
    tracking.tracking_errors,
    tracking.tracking_control,
    grasping.quadratic_potential,
    grasping.stiffening_scale,
    grasping.stiffness_at,
    grasping.grasp_stiffness,
    grasping.grasping_control_trig,
    decomposition.decode,
)

__all__ = ["compiled", "shared"]
