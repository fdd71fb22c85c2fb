"""The test bench: the PC <-> PLC line protocol and a virtual bench that plays the PLC and Motive.

* :mod:`tendonlab.bench.protocol`: message framing, checksums, the line reader (pure);
* :mod:`tendonlab.bench.plc`: the PLC's logic (the virtual bench's firmware);
* :mod:`tendonlab.bench.virtual`: :class:`VirtualBench` on a pty or TCP, with fault injection;
* :mod:`tendonlab.bench.natnet_server`: the NatNet stream of the simulated robot.

The driver that talks to a real (or virtual) PLC is :class:`tendonlab.robots.bench.BenchRobot`.
"""
