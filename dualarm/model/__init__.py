"""The model layer: parameters, the compiled kernels and the robot model on them.

``params`` (the physical parameters), ``kernels`` (verifying and calling the compiled
kernels), ``model`` (:class:`~dualarm.model.model.Model`: dynamics, kinematics, closure).
Imports nothing above it.
"""
