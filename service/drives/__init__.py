"""The simulated drives: the MuJoCo plant behind six slider drives, as a zenoh node.

- :mod:`service.drives.wall_clock`: in real time, as a real buffered drive (``prrs sim``);
- :mod:`service.drives.lockstep`: on the simulated clock, owning time (``--clock sim``);
- :mod:`service.drives.plant_drives`: what both share (the plant, the ``{ns}/cmd``
  message as drive samples, the brake and re-enabling);
- :mod:`service.drives.stalls`: the host-stall witness of the real-time drives (its
  loop, in the witness processes: :mod:`service.drives.witness`);
- :mod:`service.drives.cia402`: the CiA 402 drive profile, apart from any transport;
- :mod:`service.drives.canopen`: the CiA 402 master over CANopen (``prrs canopen``) and
  simulated CiA 402 drives on a python-can ``virtual`` bus.
"""
