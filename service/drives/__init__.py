"""The simulated drives: the MuJoCo plant behind six slider drives, as a zenoh node.

- :mod:`service.drives.wall_clock`: in real time, as a real drive (``prrs sim``);
- :mod:`service.drives.lockstep`: on the simulated clock, owning time (``--clock sim``);
- :mod:`service.drives.setpoints`: the ``{ns}/cmd`` message as drive samples;
- :mod:`service.drives.stalls`: the host-stall witness of the wall-clock drives.
"""
