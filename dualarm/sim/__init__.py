"""The simulation layer: scenario, impact, control law, controller and the time loop.

Built on :mod:`dualarm.model`; ``law`` is also traced by ``derive/`` into the compiled
closed-loop step.
"""
