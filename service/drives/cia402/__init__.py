"""The CiA 402 drive profile, apart from any transport: the objects and their scaling
(:mod:`.objects`), the power state machine (:mod:`.statemachine`) and the timing of a
cyclic synchronous position cycle (:mod:`.cycle`). Nothing here imports CANopen, so an
EtherCAT (CoE) master could use it as it is; :mod:`service.drives.canopen` is the
CANopen transport.
"""
