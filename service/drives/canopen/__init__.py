"""CiA 402 drives over CANopen: the master (``prrs canopen``) and simulated devices.

- :mod:`.config`: the drive configuration (``DRIVES.toml``) and its shipped default;
- :mod:`.errors`: what goes wrong on the bus, typed;
- :mod:`.sdo_server`, :mod:`.device`, :mod:`.rack`: simulated CiA 402 devices on a
  python-can ``virtual`` bus, their object dictionary from ``prrs_drive.eds``, driven by
  the MuJoCo plant;
- :mod:`.bringup`: the master's bring-up (and ``--check``);
- :mod:`.master_bus`: the master's side of the bus (canopen's network, SDO clients, NMT);
- :mod:`.master`: the master's cycle (SYNC, RPDO, TPDO) and its supervision;
- :mod:`.lockstep_link`: how master and simulated devices hand out simulated time;
- :mod:`.node`: the master as the service's drive node (``prrs canopen``).

The profile itself (state machine, objects, scaling, cycle timing) is
:mod:`service.drives.cia402`, which knows nothing of CANopen.
"""
