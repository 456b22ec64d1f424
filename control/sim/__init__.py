"""The simulator: the robot in MuJoCo, apart from the model it checks.

:mod:`control.sim.mujoco_model` builds the MJCF of a :class:`~control.robot.Robot` (the
closed chains as bodies, joints and nearly hard loop-closure constraints) and gives
MuJoCo's inverse dynamics, an independent check of :mod:`control.dynamics`.
:mod:`control.sim.plant` puts that physics behind six simulated slider drives (their PD
and feedforward, saturation, brakes and watchdog): what the motion service drives when
there is no real robot. Nothing outside this package imports MuJoCo; the model
(kinematics, dynamics, control laws) does not depend on it.
"""
