"""The virtual bench: a PLC and a Motive NatNet stream played by a simulated robot.

* :mod:`tendonlab.virtual.drive`: the motors (runners, limit switches, timing, the audit log),
  one model behind both PLCs;
* :mod:`tendonlab.virtual.plc`: the PLC's logic (the virtual bench's firmware);
* :mod:`tendonlab.virtual.modbus_plc`, :mod:`tendonlab.virtual.modbus_bench`: the PLC of the
  Modbus register map and its pymodbus servers (TCP, RTU on a pty);
* :mod:`tendonlab.virtual.bench`: :class:`~tendonlab.virtual.bench.VirtualBench` on a pty or TCP;
* :mod:`tendonlab.virtual.faults`: the fault injector on its link (``FAULT_KINDS``);
* :mod:`tendonlab.virtual.serve`: :func:`~tendonlab.virtual.serve.serve`, a bench served until
  stopped (``tendonlab bench serve``);
* :mod:`tendonlab.virtual.natnet_server`: the NatNet stream of the simulated robot.

It sits above :mod:`tendonlab.robots` (it drives a simulated robot) and talks the protocol of
:mod:`tendonlab.bench`, so a :class:`~tendonlab.robots.bench.BenchRobot` cannot tell it from a real PLC.
"""
