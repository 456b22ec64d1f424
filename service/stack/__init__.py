"""The whole product on one machine: the motion service and the simulated drives as real
processes on loopback (:mod:`~service.stack.launch`), time handed out on the simulated
clock by a runner (:mod:`~service.stack.runner`) playing scripts
(:mod:`~service.stack.script`), and the demo (:mod:`~service.stack.demo`). What
``prrs demo``, ``prrs run``, :mod:`service.testing`, the tests and the benchmarks run."""
