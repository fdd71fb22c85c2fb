"""The PC side of the test bench: the PC <-> PLC line protocol and the link that speaks it.

* :mod:`tendonlab.bench.protocol`: message framing, checksums, the line reader (pure);
* :mod:`tendonlab.bench.link`: :class:`~tendonlab.bench.link.PLCLink`, the serial link with safe
  retries and reconnects;
* :mod:`tendonlab.bench.modbus_map`: the Modbus register map (a checked TOML file; the reference
  map ships as ``modbus_map.toml``);
* :mod:`tendonlab.bench.modbus_link`: :class:`~tendonlab.bench.modbus_link.ModbusLink`, the same
  guarantees over Modbus TCP or RTU (pymodbus, the optional extra ``modbus``).

The robot that drives a PLC through the link is :class:`tendonlab.robots.bench.BenchRobot`
(:class:`~tendonlab.robots.bench.ModbusBenchRobot` over Modbus); the
virtual bench that plays the PLC and Motive for it is :mod:`tendonlab.virtual`.
"""
