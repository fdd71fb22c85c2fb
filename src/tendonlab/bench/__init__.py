"""The PC side of the test bench: the PC <-> PLC line protocol and the link that speaks it.

* :mod:`tendonlab.bench.protocol`: message framing, checksums, the line reader (pure);
* :mod:`tendonlab.bench.link`: :class:`~tendonlab.bench.link.PLCLink`, the serial link with safe
  retries and reconnects.

The robot that drives a PLC through the link is :class:`tendonlab.robots.bench.BenchRobot`; the
virtual bench that plays the PLC and Motive for it is :mod:`tendonlab.virtual`.
"""
